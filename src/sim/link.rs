//! One direction of `teleop sim`'s link: the impairment model of
//! `teleop_sim::impairment` (delay, jitter, loss, bursts, reordering,
//! duplication, a rate cap) in simulated time, delivering every message
//! that has arrived by a tick in arrival order. Deterministic for a seed;
//! allocation-free after construction.

use std::collections::VecDeque;
use teleop_sim::impairment::{
    Fate, Impairment, ImpairmentError, ImpairmentParams, ImpairmentStats,
};

/// The bytes a state frame takes on the rate cap (sealed `FollowerState`,
/// the larger of the two, rounded up).
pub const STATE_FRAME_BYTES: usize = 256;

/// One direction of the simulated link.
#[derive(Debug, Clone)]
pub struct SimLink<T> {
    model: Impairment,
    in_flight: VecDeque<(f64, T)>,
    /// Messages delivered early because the in-flight buffer was full.
    early: u64,
}

impl<T: Copy> SimLink<T> {
    /// A link with these impairments for messages sent every `period` (s).
    ///
    /// # Errors
    /// [`ImpairmentError`] for a parameter out of range.
    pub fn new(params: ImpairmentParams, period: f64, seed: u64) -> Result<Self, ImpairmentError> {
        let span = params.delay + params.jitter * 2.0 + params.max_queue.min(1.0);
        let cap = 2 * ((span / period.max(1e-6)).ceil() as usize + 4);
        Ok(Self {
            model: Impairment::new(params, seed)?,
            in_flight: VecDeque::with_capacity(cap),
            early: 0,
        })
    }

    /// Send `message` at `t` (s).
    pub fn send(&mut self, t: f64, message: T) {
        if let Fate::Delivered(arrivals) = self.model.send(t, STATE_FRAME_BYTES) {
            for a in arrivals.into_iter().flatten() {
                if self.in_flight.len() == self.in_flight.capacity() {
                    // Not at the sizing above; deliver the oldest rather than grow.
                    self.in_flight.pop_front();
                    self.early += 1;
                }
                // After every message arriving at the same time or earlier:
                // equal arrivals keep the order they were sent in.
                let at = self.in_flight.partition_point(|(b, _)| *b <= a);
                self.in_flight.insert(at, (a, message));
            }
        }
    }

    /// Hand every message arrived by `t` (s) to `deliver`, in arrival order.
    pub fn deliver(&mut self, t: f64, mut deliver: impl FnMut(&T)) {
        while let Some((arrival, m)) = self.in_flight.front() {
            if *arrival > t + 1e-9 {
                break;
            }
            deliver(m);
            self.in_flight.pop_front();
        }
    }

    /// What the link has done (sent, lost, dropped, duplicated).
    pub fn stats(&self) -> ImpairmentStats {
        self.model.stats()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lossy_reordering_link_delivers_in_arrival_order_and_is_seeded() {
        let p = ImpairmentParams {
            delay: 0.01,
            jitter: 0.005,
            loss: 0.1,
            duplicate: 0.05,
            reorder: true,
            ..ImpairmentParams::NONE
        };
        let run = |seed| {
            let mut l = SimLink::new(p, 1e-3, seed).unwrap();
            let mut got = Vec::new();
            for k in 0..2000u32 {
                let t = f64::from(k) * 1e-3;
                l.send(t, k);
                l.deliver(t, |&m| got.push((k, m)));
            }
            (got, l.stats())
        };
        let (a, stats) = run(3);
        assert_eq!(a, run(3).0);
        // Lost about 10 %, duplicated about 5 %, some out of order; every
        // message arrives at least the delay after it was sent.
        let n = a.len() as f64;
        assert!((1700.0..1950.0).contains(&n), "{n} delivered of 2000");
        assert!(stats.lost > 120 && stats.duplicated > 50, "{stats:?}");
        assert!(a.iter().all(|&(at, m)| at >= m + 10));
        assert!(a.windows(2).any(|w| w[1].1 < w[0].1), "nothing reordered");
    }
}
