//! The parts both sides' laws share: the wave channel's transmission
//! (plain, integrated, or CSM) and the port's velocity filter and
//! passivity observer/controller.

use super::{Scheme, SchemeSettings};
use crate::scheme::csm::{CsmPacket, CsmReceiver, CsmSender};
use crate::scheme::filter::FilteredDerivative;
use crate::scheme::passivity::{PassivityController, PassivityObserver};
use crate::scheme::wave_integral::{EnergyConservingFilter, WaveIntegral, WaveIntegrator};
use crate::JointVector;

/// Capacity of the CSM FIFO (samples): 64 ticks, 64 ms at 1 kHz.
pub const CSM_FIFO: usize = 64;

/// One side's half of the wave transmission (eqs 1.11-1.16 of 001).
#[derive(Debug, Clone, Copy)]
pub(super) struct WaveLink<const N: usize> {
    integral_tx: WaveIntegrator<N>,
    integral_rx: EnergyConservingFilter<N>,
    csm_tx: CsmSender<N>,
    csm_rx: CsmReceiver<N, CSM_FIFO>,
}

impl<const N: usize> WaveLink<N> {
    pub(super) fn new(convergence: f64) -> Self {
        Self {
            integral_tx: WaveIntegrator::default(),
            integral_rx: EnergyConservingFilter::new(convergence),
            csm_tx: CsmSender::default(),
            csm_rx: CsmReceiver::default(),
        }
    }

    /// Every received packet's wave data (the lossy-network variants need
    /// each one, not only the newest).
    pub(super) fn receive(
        &mut self,
        scheme: Scheme,
        wave: &JointVector<N>,
        energy: &JointVector<N>,
        index: u64,
    ) {
        match scheme {
            Scheme::WaveIntegral => self.integral_rx.receive(&WaveIntegral {
                integral: *wave,
                energy: *energy,
            }),
            Scheme::Csm => self.csm_rx.receive(&CsmPacket { sum: *wave, index }),
            _ => {}
        }
    }

    /// This tick's incoming wave `v`: the newest plain wave held, or what
    /// the energy-conserving filter or the CSM FIFO releases.
    pub(super) fn incoming(
        &mut self,
        scheme: Scheme,
        held: &JointVector<N>,
        dt: f64,
    ) -> JointVector<N> {
        match scheme {
            Scheme::WaveIntegral => self.integral_rx.step(dt),
            Scheme::Csm => self.csm_rx.step(),
            _ => *held,
        }
    }

    /// What to send for the outgoing wave `u`: `(wave, wave_energy)` of the packet.
    pub(super) fn outgoing(
        &mut self,
        scheme: Scheme,
        u: &JointVector<N>,
        dt: f64,
    ) -> (JointVector<N>, JointVector<N>) {
        match scheme {
            Scheme::WaveIntegral => {
                let s = self.integral_tx.step(u, dt);
                (s.integral, s.energy)
            }
            Scheme::Csm => (self.csm_tx.step(u).sum, JointVector::zeros()),
            Scheme::Wave => (*u, JointVector::zeros()),
            _ => (JointVector::zeros(), JointVector::zeros()),
        }
    }
}

/// One side's port: the encoder's filtered rate, the passivity observer
/// and, if configured, the passivity controller (impedance causality).
#[derive(Debug, Clone, Copy)]
pub(super) struct Port<const N: usize> {
    derivative: FilteredDerivative<N>,
    pub(super) observer: PassivityObserver,
    controller: Option<PassivityController>,
    /// Ticks sent so far.
    pub(super) index: u64,
    /// The filtered rate of this tick (rad/s).
    pub(super) velocity: JointVector<N>,
}

impl<const N: usize> Port<N> {
    pub(super) fn new(s: &SchemeSettings<N>) -> Self {
        Self {
            derivative: FilteredDerivative::new(JointVector::repeat(s.velocity_filter)),
            observer: PassivityObserver::new(s.passivity),
            controller: s
                .passivity_controller
                .map(|max_damping| PassivityController { max_damping }),
            index: 0,
            velocity: JointVector::zeros(),
        }
    }

    /// Restart the velocity filter (teleoperation starts).
    pub(super) fn reset(&mut self) {
        self.derivative.reset();
    }

    /// Differentiate this tick's encoder reading `q` (rad).
    pub(super) fn sense(&mut self, q: &JointVector<N>, dt: f64) -> JointVector<N> {
        self.velocity = self.derivative.step(q, dt);
        self.velocity
    }

    /// The channel torque `torque` (channel → device) after the passivity
    /// controller, if any: `τ − α q̇` with the least `α ≥ 0` that keeps the
    /// observed energy non-negative (Hannaford & Ryu).
    pub(super) fn passive(&self, torque: &JointVector<N>, dt: f64) -> JointVector<N> {
        match &self.controller {
            Some(pc) => pc.impedance(&self.observer, torque, &self.velocity, dt),
            None => *torque,
        }
    }

    /// Record this tick's channel power `torque · velocity` (W) and count
    /// the tick; returns the packet index.
    pub(super) fn account(
        &mut self,
        torque: &JointVector<N>,
        velocity: &JointVector<N>,
        dt: f64,
    ) -> u64 {
        self.observer.observe(torque.dot(velocity), dt);
        self.index += 1;
        self.index
    }
}
