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

use crate::JointVector;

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

/// The receiving side's energy-conserving filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyConservingFilter<const N: usize> {
    /// Time (s) over which the output integral closes the gap to the received one.
    convergence: f64,
    received: WaveIntegral<N>,
    output: WaveIntegral<N>,
}

impl<const N: usize> EnergyConservingFilter<N> {
    /// A filter at rest closing gaps over `convergence` (s; at least one tick is used).
    pub fn new(convergence: f64) -> Self {
        Self {
            convergence,
            received: WaveIntegral::zero(),
            output: WaveIntegral::zero(),
        }
    }

    /// A packet as it arrives. The energies only grow, so a packet with less
    /// energy than the latest one on any joint is older (reordered or
    /// repeated) and is ignored; so is one that is not finite.
    pub fn receive(&mut self, packet: &WaveIntegral<N>) {
        let finite = packet
            .integral
            .iter()
            .chain(packet.energy.iter())
            .all(|v| v.is_finite());
        let newer = (0..N).all(|j| packet.energy[j] >= self.received.energy[j]);
        if finite && newer {
            self.received = *packet;
        }
    }

    /// This tick's output wave `u_out` (held for `dt` s).
    pub fn step(&mut self, dt: f64) -> JointVector<N> {
        let horizon = self.convergence.max(dt);
        let mut u = JointVector::zeros();
        for j in 0..N {
            let want = (self.received.integral[j] - self.output.integral[j]) / horizon;
            let available = (self.received.energy[j] - self.output.energy[j]).max(0.0);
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
        ) {
            let dt = 1e-3;
            let mut tx = WaveIntegrator::<1>::default();
            let mut rx = EnergyConservingFilter::<1>::new(0.005);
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
                        rx.receive(&sent[i.saturating_sub(3)]);
                    } else {
                        rx.receive(&sent[i]);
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

    #[test]
    fn an_older_packet_is_ignored() {
        let mut rx = EnergyConservingFilter::<1>::new(0.0);
        let newer = WaveIntegral {
            integral: Vector1::new(2.0),
            energy: Vector1::new(1e4),
        };
        let older = WaveIntegral {
            integral: Vector1::new(1.0),
            energy: Vector1::new(1.0),
        };
        rx.receive(&newer);
        rx.receive(&older);
        rx.step(1e-3);
        assert_eq!(rx.output().integral[0], 2.0);
    }
}
