//! Link impairments of one direction, as a pure model in simulated or real
//! time: constant delay, jitter, loss (random, or bursty by the two-state
//! Gilbert-Elliott model), reordering, duplication and a bandwidth cap with a
//! bounded queue. The same model drives `teleop sim`'s link and the
//! `teleop netem` proxy between real daemons, so one experiment runs both
//! ways; it is deterministic for a seed.
//!
//! Per packet of `bytes` sent at `t` ([`Impairment::send`]):
//! 1. **Bandwidth:** with a cap of `rate` bit/s the packet leaves when the
//!    link is free, `bytes·8/rate` after the previous one left. If it would
//!    wait longer than `max_queue` it is dropped (a tail-drop queue).
//! 2. **Loss:** with a mean burst length `burst ≤ 1`, each packet is lost with
//!    probability `loss`; otherwise a Gilbert-Elliott chain with a lossless
//!    good state and an all-losing bad state, `P(bad → good) = 1/burst` and
//!    `P(good → bad) = loss/(burst (1 − loss))`, loses the same fraction
//!    `loss` on average in bursts of mean length `burst`.
//! 3. **Delay:** it arrives `delay + U(0, jitter)` after leaving; unless
//!    `reorder` is set, never before the packet sent before it.
//! 4. **Duplication:** with probability `duplicate` a second copy arrives a
//!    further `U(0, jitter)` later.

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// The impairments of one direction (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImpairmentParams {
    /// Constant one-way delay (s).
    pub delay: f64,
    /// Jitter added to each packet, uniform in `0 ..= jitter` (s).
    pub jitter: f64,
    /// Mean fraction of packets lost, `0 ..= 0.95`.
    pub loss: f64,
    /// Mean length of a loss burst (packets, ≥ 1; 1 is independent loss).
    pub burst: f64,
    /// Fraction of packets delivered twice, `0 ..= 1`.
    pub duplicate: f64,
    /// Whether jitter may deliver packets out of order.
    pub reorder: bool,
    /// Bandwidth cap (bit/s); 0 is no cap.
    pub rate: f64,
    /// Longest wait in the queue before a packet is dropped (s).
    pub max_queue: f64,
}

impl ImpairmentParams {
    /// A perfect link.
    pub const NONE: Self = Self {
        delay: 0.0,
        jitter: 0.0,
        loss: 0.0,
        burst: 1.0,
        duplicate: 0.0,
        reorder: false,
        rate: 0.0,
        max_queue: 1.0,
    };

    /// Check every value against its range.
    ///
    /// # Errors
    /// [`ImpairmentError`] naming the first parameter out of range.
    pub fn validate(&self) -> Result<(), ImpairmentError> {
        let check = |name, value: f64, min, max| {
            if value.is_finite() && (min..=max).contains(&value) {
                Ok(())
            } else {
                Err(ImpairmentError {
                    name,
                    value,
                    min,
                    max,
                })
            }
        };
        check("delay (s)", self.delay, 0.0, 60.0)?;
        check("jitter (s)", self.jitter, 0.0, 60.0)?;
        check("loss (fraction)", self.loss, 0.0, 0.95)?;
        check("burst (packets)", self.burst, 1.0, 1e6)?;
        if self.burst > 1.0 {
            let p_gb = self.loss / (self.burst * (1.0 - self.loss));
            check(
                "loss / (burst (1 - loss)), the good-to-bad probability",
                p_gb,
                0.0,
                1.0,
            )?;
        }
        check("duplicate (fraction)", self.duplicate, 0.0, 1.0)?;
        check("rate (bit/s)", self.rate, 0.0, 1e12)?;
        check("max_queue (s)", self.max_queue, 0.0, 60.0)
    }
}

/// A parameter of [`ImpairmentParams`] out of range.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("link impairment {name} = {value} is outside {min} ..= {max}")]
pub struct ImpairmentError {
    /// The parameter, with its unit.
    pub name: &'static str,
    /// Its value.
    pub value: f64,
    /// Smallest allowed.
    pub min: f64,
    /// Largest allowed.
    pub max: f64,
}

/// What happened to one packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fate {
    /// Delivered at these times (s): once, or twice when duplicated.
    Delivered([Option<f64>; 2]),
    /// Lost on the way.
    Lost,
    /// Dropped by the full queue of the bandwidth cap.
    QueueFull,
}

/// Counts of what the link did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ImpairmentStats {
    /// Packets offered.
    pub sent: u64,
    /// Packets lost.
    pub lost: u64,
    /// Packets dropped by the queue.
    pub queue_dropped: u64,
    /// Extra copies delivered.
    pub duplicated: u64,
}

/// One direction of an impaired link (see the module documentation).
#[derive(Debug, Clone)]
pub struct Impairment {
    params: ImpairmentParams,
    rng: SmallRng,
    bad: bool,
    free_at: f64,
    last_arrival: f64,
    stats: ImpairmentStats,
}

impl Impairment {
    /// A link with these impairments, seeded.
    ///
    /// # Errors
    /// [`ImpairmentError`] for a parameter out of range.
    pub fn new(params: ImpairmentParams, seed: u64) -> Result<Self, ImpairmentError> {
        params.validate()?;
        Ok(Self {
            params,
            rng: SmallRng::seed_from_u64(seed),
            bad: false,
            free_at: f64::NEG_INFINITY,
            last_arrival: f64::NEG_INFINITY,
            stats: ImpairmentStats::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ImpairmentParams {
        &self.params
    }

    /// What the link has done so far.
    pub fn stats(&self) -> ImpairmentStats {
        self.stats
    }

    /// The fate of a packet of `bytes` bytes sent at `t` (s).
    pub fn send(&mut self, t: f64, bytes: usize) -> Fate {
        let p = self.params;
        self.stats.sent += 1;
        let depart = if p.rate > 0.0 {
            let start = self.free_at.max(t);
            if start - t > p.max_queue {
                self.stats.queue_dropped += 1;
                return Fate::QueueFull;
            }
            self.free_at = start + bytes as f64 * 8.0 / p.rate;
            self.free_at
        } else {
            t
        };
        if self.lost() {
            self.stats.lost += 1;
            return Fate::Lost;
        }
        let mut arrival = depart + p.delay + self.jitter();
        if !p.reorder {
            arrival = arrival.max(self.last_arrival);
        }
        self.last_arrival = self.last_arrival.max(arrival);
        let copy = (p.duplicate > 0.0 && self.rng.gen_bool(p.duplicate)).then(|| {
            self.stats.duplicated += 1;
            arrival + self.jitter()
        });
        if let Some(c) = copy {
            self.last_arrival = self.last_arrival.max(c);
        }
        Fate::Delivered([Some(arrival), copy])
    }

    fn jitter(&mut self) -> f64 {
        if self.params.jitter > 0.0 {
            self.rng.gen_range(0.0..=self.params.jitter)
        } else {
            0.0
        }
    }

    fn lost(&mut self) -> bool {
        let p = self.params;
        if p.loss <= 0.0 {
            return false;
        }
        if p.burst <= 1.0 {
            return self.rng.gen_bool(p.loss);
        }
        // Gilbert-Elliott: the state of this packet, then its loss.
        let switch = if self.bad {
            1.0 / p.burst
        } else {
            p.loss / (p.burst * (1.0 - p.loss))
        };
        if self.rng.gen_bool(switch.clamp(0.0, 1.0)) {
            self.bad = !self.bad;
        }
        self.bad
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(params: ImpairmentParams, n: usize, seed: u64) -> (Vec<Fate>, ImpairmentStats) {
        let mut l = Impairment::new(params, seed).unwrap();
        let fates = (0..n).map(|k| l.send(k as f64 * 1e-3, 100)).collect();
        (fates, l.stats())
    }

    #[test]
    fn a_perfect_link_delivers_everything_at_once_in_order() {
        let (fates, stats) = run(ImpairmentParams::NONE, 100, 1);
        for (k, f) in fates.iter().enumerate() {
            assert_eq!(*f, Fate::Delivered([Some(k as f64 * 1e-3), None]));
        }
        assert_eq!(stats.lost + stats.queue_dropped + stats.duplicated, 0);
    }

    #[test]
    fn delay_and_jitter_bound_every_arrival_and_order_is_kept() {
        let p = ImpairmentParams {
            delay: 0.05,
            jitter: 0.01,
            ..ImpairmentParams::NONE
        };
        let (fates, _) = run(p, 2000, 2);
        let mut last = f64::NEG_INFINITY;
        for (k, f) in fates.iter().enumerate() {
            let Fate::Delivered([Some(a), None]) = *f else {
                panic!("{f:?}")
            };
            let sent = k as f64 * 1e-3;
            assert!(a >= sent + 0.05 && a >= last, "packet {k}");
            // in order: a packet waits at most for the jitter of one before it
            assert!(a <= sent + 0.06 + 1e-12);
            last = a;
        }
    }

    #[test]
    fn reordering_happens_only_when_allowed() {
        let p = ImpairmentParams {
            jitter: 0.01,
            reorder: true,
            ..ImpairmentParams::NONE
        };
        let (fates, _) = run(p, 1000, 3);
        let arrivals: Vec<f64> = fates
            .iter()
            .map(|f| match f {
                Fate::Delivered([Some(a), _]) => *a,
                _ => unreachable!(),
            })
            .collect();
        assert!(arrivals.windows(2).any(|w| w[1] < w[0]));
    }

    #[test]
    fn random_and_bursty_loss_have_the_mean_and_burst_length_asked_for() {
        let n = 200_000;
        for burst in [1.0, 8.0] {
            let p = ImpairmentParams {
                loss: 0.1,
                burst,
                ..ImpairmentParams::NONE
            };
            let (fates, stats) = run(p, n, 4);
            let rate = stats.lost as f64 / n as f64;
            assert!((rate - 0.1).abs() < 0.01, "burst {burst}: loss {rate}");
            // Mean length of runs of consecutive losses.
            let (mut runs, mut in_run) = (0u64, false);
            for f in &fates {
                let lost = *f == Fate::Lost;
                if lost && !in_run {
                    runs += 1;
                }
                in_run = lost;
            }
            let mean = stats.lost as f64 / runs as f64;
            let expected = if burst > 1.0 { burst } else { 1.0 / 0.9 };
            assert!(
                (mean - expected).abs() < 0.1 * expected,
                "burst {burst}: runs of {mean}"
            );
        }
    }

    #[test]
    fn the_rate_cap_spaces_packets_and_its_queue_drops_the_excess() {
        // 100-byte packets every 1 ms offered to 400 kbit/s: 2 ms each, so
        // the queue grows by 1 ms per packet until it holds 20 ms; from then
        // on every other packet finds it full (half of the last ~80).
        let p = ImpairmentParams {
            rate: 400e3,
            max_queue: 0.02,
            ..ImpairmentParams::NONE
        };
        let (fates, stats) = run(p, 100, 5);
        let Fate::Delivered([Some(first), _]) = fates[0] else {
            panic!()
        };
        let Fate::Delivered([Some(second), _]) = fates[1] else {
            panic!()
        };
        assert!((first - 0.002).abs() < 1e-12 && (second - 0.004).abs() < 1e-12);
        assert!((35..=45).contains(&stats.queue_dropped), "{stats:?}");
        assert!(fates.contains(&Fate::QueueFull));
    }

    #[test]
    fn duplicates_arrive_after_the_original() {
        let p = ImpairmentParams {
            duplicate: 0.5,
            jitter: 0.002,
            ..ImpairmentParams::NONE
        };
        let (fates, stats) = run(p, 1000, 6);
        assert!((400..600).contains(&stats.duplicated), "{stats:?}");
        for f in fates {
            if let Fate::Delivered([Some(a), Some(b)]) = f {
                assert!(b >= a);
            }
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_link() {
        let p = ImpairmentParams {
            loss: 0.2,
            burst: 3.0,
            jitter: 0.01,
            duplicate: 0.1,
            reorder: true,
            ..ImpairmentParams::NONE
        };
        assert_eq!(run(p, 500, 7).0, run(p, 500, 7).0);
        assert_ne!(run(p, 500, 7).0, run(p, 500, 8).0);
    }

    #[test]
    fn parameters_out_of_range_are_named() {
        let bad = ImpairmentParams {
            loss: 0.99,
            ..ImpairmentParams::NONE
        };
        assert_eq!(Impairment::new(bad, 1).unwrap_err().name, "loss (fraction)");
        let bad = ImpairmentParams {
            loss: 0.9,
            burst: 1.01,
            ..ImpairmentParams::NONE
        };
        let e = Impairment::new(bad, 1).unwrap_err();
        assert!(e.name.contains("good-to-bad"), "{e}");
        let bad = ImpairmentParams {
            delay: f64::NAN,
            ..ImpairmentParams::NONE
        };
        assert!(Impairment::new(bad, 1)
            .unwrap_err()
            .to_string()
            .contains("delay (s) = NaN"));
    }
}
