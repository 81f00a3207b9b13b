//! Wave integral transmission with the energy-conserving filter (001 §1.5.7,
//! eq 1.11, after Niemeyer & Slotine).
//!
//! Instead of the wave `u_in`, the sender transmits its integral
//! `Û_in = ∫u_in dt = (b x + p)/√(2b)` (eq 1.11: position, not velocity,
//! information) and its energy `E_in = ∫½u_in² dt`. A lost, late or
//! repeated packet loses nothing: the next one carries the integrals. The
//! receiver's filter drives its output integral `Û_out` towards the delayed
//! `Û_delay` while spending no more energy than has arrived,
//! `E_out ≤ E_delay` (so the channel stays passive in each direction), and the
//! output wave is the rate at which it does so.
//!
//! ## What `Û_delay` is: a playout delay
//! 001 leaves open which `Û_delay` the filter follows. Following the newest
//! integral received, as this filter first did (closing the gap over a 5 ms
//! horizon), cannot be paid for after a loss burst: while nothing arrives the
//! output stops, and at the end of the burst the gap `G` of the `n` lost
//! waves must be closed on top of the waves that keep coming. With a wave that
//! holds a steady value `c` (a static force on a wave port: the follower
//! holding its arm against its model's error) that takes, by Cauchy-Schwarz,
//! at least `c G = n c² dt` of extra energy, twice the `n ½c² dt` the lost
//! waves carried. The rest of the gap stays, every burst adds to it, and the
//! follower drifts: `teleop sim` on `base-free` with 10 % loss in bursts of 10
//! (or reordering by 3 ms of jitter) put the end effector past its −12° stop
//! in 8-16 s, where plain waves and CSM (whose FIFO is a playout buffer)
//! stayed bounded (`tests/lossy_passivity.rs`).
//!
//! So the receiver plays the integral a fixed `playout` behind the newest
//! index it has received (the sender's tick, [`super::bilateral`]'s packet
//! index), as a jitter buffer does: every sample that has arrived by then is
//! used, and a run of lost samples between two that arrived is bridged by
//! linear interpolation of the integral, a constant wave over the gap, which
//! carries the exact integral with no more energy than the lost waves had
//! (Cauchy-Schwarz again). A burst shorter than the playout costs nothing but
//! that constant stretch; after a longer one the playout jumps ahead to
//! `playout` behind the newest sample, and what the energy then cannot pay
//! for is closed later, as before. The price is the playout delay itself,
//! added to the link's in each direction; the energy limit is kept whatever
//! the packets say, so a malformed or hostile sequence cannot make the
//! channel active.

use crate::JointVector;

/// Samples the receiver keeps (sender ticks): the longest playout is one less.
pub const PLAYOUT_CAPACITY: usize = 128;

/// One packet of wave integral transmission, per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaveIntegral<const N: usize> {
    /// `Û_in = ∫u_in dt` (√J·√s).
    pub integral: JointVector<N>,
    /// `E_in = ∫½u_in² dt` (J).
    pub energy: JointVector<N>,
}

impl<const N: usize> WaveIntegral<N> {
    /// Nothing sent yet.
    pub fn zero() -> Self {
        Self {
            integral: JointVector::zeros(),
            energy: JointVector::zeros(),
        }
    }

    fn is_finite(&self) -> bool {
        self.integral
            .iter()
            .chain(self.energy.iter())
            .all(|v| v.is_finite())
    }
}

/// The sending side: accumulates the outgoing wave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaveIntegrator<const N: usize> {
    sent: WaveIntegral<N>,
}

impl<const N: usize> Default for WaveIntegrator<N> {
    fn default() -> Self {
        Self {
            sent: WaveIntegral::zero(),
        }
    }
}

impl<const N: usize> WaveIntegrator<N> {
    /// Add this tick's outgoing wave `u` (held for `dt` s); returns the packet to send.
    pub fn step(&mut self, u: &JointVector<N>, dt: f64) -> WaveIntegral<N> {
        self.sent.integral += u * dt;
        self.sent.energy += u.component_mul(u) * (0.5 * dt);
        self.sent
    }
}

/// The receiving side's energy-conserving filter with its playout buffer
/// (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyConservingFilter<const N: usize> {
    /// Playout delay behind the newest sample received (s).
    playout: f64,
    /// Received samples by sender tick (`index % PLAYOUT_CAPACITY`; index 0: empty).
    ring: [(u64, WaveIntegral<N>); PLAYOUT_CAPACITY],
    /// The newest sample received and its index (0: none yet).
    newest: (u64, WaveIntegral<N>),
    /// The latest sample at or before the playout position (index, integral).
    base: (u64, JointVector<N>),
    /// The sender tick being played (≤ 0: before the first; `None`: not started).
    cursor: Option<i64>,
    output: WaveIntegral<N>,
}

impl<const N: usize> EnergyConservingFilter<N> {
    /// A filter at rest playing `playout` (s) behind the newest sample; the
    /// playout is rounded to ticks at each step and capped at
    /// `PLAYOUT_CAPACITY − 1` ticks.
    pub fn new(playout: f64) -> Self {
        Self {
            playout,
            ring: [(0, WaveIntegral::zero()); PLAYOUT_CAPACITY],
            newest: (0, WaveIntegral::zero()),
            base: (0, JointVector::zeros()),
            cursor: None,
            output: WaveIntegral::zero(),
        }
    }

    /// The packet of sender tick `index` (from 1) as it arrives, in any
    /// order. One that is not finite, of index 0, already played, or whose
    /// energy is below the newest one's on any joint while its index is
    /// above it (energies only grow), is ignored.
    pub fn receive(&mut self, packet: &WaveIntegral<N>, index: u64) {
        let played = self
            .cursor
            .is_some_and(|c| i64::try_from(index).is_ok_and(|i| i <= c));
        if index == 0 || played || !packet.is_finite() {
            return;
        }
        if index > self.newest.0 {
            let grows = (0..N).all(|j| packet.energy[j] >= self.newest.1.energy[j]);
            if !grows {
                return;
            }
            self.newest = (index, *packet);
        }
        self.ring[(index % PLAYOUT_CAPACITY as u64) as usize] = (index, *packet);
    }

    /// The stored integral of tick `index`, if it is still in the ring.
    fn sample(&self, index: u64) -> Option<JointVector<N>> {
        let (i, p) = &self.ring[(index % PLAYOUT_CAPACITY as u64) as usize];
        (*i == index && index != 0).then_some(p.integral)
    }

    /// The integral to play at the cursor: the sample there, or the line
    /// between the nearest samples around it.
    fn target(&mut self, cursor: i64) -> JointVector<N> {
        let Ok(p) = u64::try_from(cursor) else {
            return JointVector::zeros();
        };
        if p >= self.newest.0 {
            return self.newest.1.integral;
        }
        if let Some(u) = self.sample(p) {
            self.base = (p, u);
            return u;
        }
        let floor = p
            .saturating_sub(PLAYOUT_CAPACITY as u64 - 1)
            .max(self.base.0 + 1);
        if let Some((i, u)) = (floor..p)
            .rev()
            .find_map(|i| self.sample(i).map(|u| (i, u)))
        {
            self.base = (i, u);
        }
        let (i0, u0) = self.base;
        let (i1, u1) = (p + 1..self.newest.0)
            .find_map(|i| self.sample(i).map(|u| (i, u)))
            .unwrap_or((self.newest.0, self.newest.1.integral));
        if i1 <= i0 {
            return u1;
        }
        u0 + (u1 - u0) * ((p - i0) as f64 / (i1 - i0) as f64)
    }

    /// This tick's output wave `u_out` (held for `dt` s).
    pub fn step(&mut self, dt: f64) -> JointVector<N> {
        if self.newest.0 == 0 || dt.is_nan() || dt <= 0.0 {
            return JointVector::zeros();
        }
        let delay = ((self.playout / dt).round().max(0.0) as i64).min(PLAYOUT_CAPACITY as i64 - 1);
        // One sender tick per tick from `delay` behind the first sample,
        // never more than that behind the newest (after an outage: skip
        // ahead), never past it (stall).
        let newest = i64::try_from(self.newest.0).unwrap_or(i64::MAX);
        let cursor = self
            .cursor
            .map_or(newest - delay, |c| c + 1)
            .max(newest - delay)
            .min(newest);
        self.cursor = Some(cursor);
        let target = self.target(cursor);
        let mut u = JointVector::zeros();
        for j in 0..N {
            let want = (target[j] - self.output.integral[j]) / dt;
            let available = (self.newest.1.energy[j] - self.output.energy[j]).max(0.0);
            let most = (2.0 * available / dt).sqrt();
            u[j] = want.clamp(-most, most);
        }
        self.output.integral += u * dt;
        self.output.energy += u.component_mul(&u) * (0.5 * dt);
        u
    }

    /// What the filter has output so far (its `Û_out`, `E_out`).
    pub fn output(&self) -> WaveIntegral<N> {
        self.output
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;
    use proptest::prelude::*;

    proptest! {
        /// Under loss, reordering and delay the receiver never outputs more
        /// energy than the sender put in, and once packets flow again its
        /// integral catches up with the sender's (no drift).
        #[test]
        fn passive_and_drift_free_under_loss(
            waves in proptest::collection::vec(-5.0f64..5.0, 50..300),
            lost in proptest::collection::vec(any::<bool>(), 50..300),
            delay in 0usize..80,
            playout in 0usize..30,
        ) {
            let dt = 1e-3;
            let mut tx = WaveIntegrator::<1>::default();
            let mut rx = EnergyConservingFilter::<1>::new(playout as f64 * dt);
            let mut sent = Vec::new();
            let mut energy_out = 0.0;
            let total = waves.len() + delay + 400;
            for k in 0..total {
                let u = if k < waves.len() { waves[k] } else { 0.0 };
                sent.push(tx.step(&Vector1::new(u), dt));
                // Packets sent `delay` ticks ago arrive, unless lost; a lost
                // one is followed by a repeat of an older packet (reordering).
                if k >= delay {
                    let i = k - delay;
                    if lost.get(i % lost.len()).copied().unwrap_or(false) && k < waves.len() {
                        let old = i.saturating_sub(3);
                        rx.receive(&sent[old], old as u64 + 1);
                    } else {
                        rx.receive(&sent[i], i as u64 + 1);
                    }
                }
                let out = rx.step(dt)[0];
                energy_out += 0.5 * out * out * dt;
                prop_assert!(energy_out <= sent[k].energy[0] + 1e-12);
            }
            let gap = (rx.output().integral[0] - sent[total - 1].integral[0]).abs();
            // Whatever energy allowed: the output ends within the part of the
            // integral it had no energy left to move.
            let spare = sent[total - 1].energy[0] - rx.output().energy[0];
            prop_assert!(gap < 1e-6 || spare < 1e-6, "gap {gap} with {spare} J unspent");
        }
    }

    /// The sender's waves of ticks `1..=ticks`, `c` held, through bursts of
    /// `burst` lost packets every 50; returns the receiver's largest gap to
    /// the sender's integral `playout` ticks earlier, over the last 500 ticks.
    fn steady_wave_through_bursts(playout: usize, burst: usize) -> f64 {
        let (dt, c, ticks) = (1e-3, 2.0, 3000usize);
        let mut tx = WaveIntegrator::<1>::default();
        let mut rx = EnergyConservingFilter::<1>::new(playout as f64 * dt);
        let mut sent = Vec::new();
        let mut worst = 0.0f64;
        for k in 1..=ticks {
            sent.push(tx.step(&Vector1::new(c), dt));
            if k % 50 >= burst {
                rx.receive(&sent[k - 1], k as u64);
            }
            rx.step(dt);
            if k > ticks - 500 {
                let gap = sent[k - 1 - playout].integral[0] - rx.output().integral[0];
                worst = worst.max(gap.abs());
            }
        }
        worst
    }

    /// A static force on a wave port is a steady wave. Closing the gap of a
    /// burst at the newest sample costs twice the energy the lost waves
    /// carried, so without a playout the gap stays and grows burst by burst
    /// (the follower's drift); with a playout longer than the bursts the
    /// lost stretch is bridged by interpolation and nothing is lost.
    #[test]
    fn a_playout_longer_than_the_bursts_keeps_a_steady_wave_exact() {
        let without = steady_wave_through_bursts(0, 10);
        let with = steady_wave_through_bursts(20, 10);
        assert!(without > 0.05, "no drift without a playout: {without}");
        assert!(with < 1e-9, "gap {with} with a 20-tick playout");
    }

    #[test]
    fn an_older_packet_does_not_replace_the_newest() {
        let mut rx = EnergyConservingFilter::<1>::new(0.0);
        let newer = WaveIntegral {
            integral: Vector1::new(2.0),
            energy: Vector1::new(1e4),
        };
        let older = WaveIntegral {
            integral: Vector1::new(1.0),
            energy: Vector1::new(1.0),
        };
        rx.receive(&newer, 2);
        rx.receive(&older, 1);
        rx.step(1e-3);
        assert_eq!(rx.output().integral[0], 2.0);
        // A later index with less energy is not a real packet.
        rx.receive(&older, 3);
        rx.step(1e-3);
        assert_eq!(rx.output().integral[0], 2.0);
    }
}
