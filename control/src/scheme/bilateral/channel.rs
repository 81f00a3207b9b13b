//! The parts both sides' laws share: the wave channel's transmission
//! (plain, integrated, or CSM) and the port's velocity filter and
//! passivity observer/controller.

use super::{Scheme, SchemeSettings};
use crate::scheme::csm::{CsmPacket, CsmReceiver, CsmSender};
use crate::scheme::filter::FilteredDerivative;
use crate::scheme::passivity::{PassivityController, PassivityObserver, PortEnergy};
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
    /// `playout`: the energy-conserving filter's playout delay (s);
    /// `period`: the nominal control period (s), the time one CSM sample
    /// and one wave-integral sample index stand for.
    pub(super) fn new(playout: f64, period: f64) -> Self {
        Self {
            integral_tx: WaveIntegrator::default(),
            integral_rx: EnergyConservingFilter::new(playout, period),
            csm_tx: CsmSender::new(period),
            csm_rx: CsmReceiver::new(period),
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
            Scheme::WaveIntegral => self.integral_rx.receive(
                &WaveIntegral {
                    integral: *wave,
                    energy: *energy,
                },
                index,
            ),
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
            Scheme::Csm => self.csm_rx.step(dt),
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
            Scheme::Csm => (self.csm_tx.step(u, dt).sum, JointVector::zeros()),
            Scheme::Wave => (*u, JointVector::zeros()),
            _ => (JointVector::zeros(), JointVector::zeros()),
        }
    }
}

/// Time constant of the derivative that gives the port's flow `q̇` to the
/// passivity observer and controller (s), on both sides whatever the law's
/// own velocity filter: the observer needs the flow in phase with the
/// effort it multiplies (001's 25 ms master filter lags 45° at 6 Hz, and
/// its power `τ · q̇` then reads energy that did not flow). 2 ms, 001's
/// slave filter: 7° at 10 Hz.
pub(super) const PORT_FLOW_FILTER: f64 = 0.002;

/// One side's port: the encoder's filtered rate the law uses, the flow the
/// passivity observer and controller use ([`PORT_FLOW_FILTER`]), the
/// observer and, if configured, the controller (impedance causality, or on
/// the waves of a wave channel).
#[derive(Debug, Clone, Copy)]
pub(super) struct Port<const N: usize> {
    derivative: FilteredDerivative<N>,
    flow_derivative: FilteredDerivative<N>,
    pub(super) observer: PassivityObserver,
    controller: Option<PassivityController>,
    /// Energies through the device port, split by the sign of `τ · q̇` (J):
    /// the two-port's own balance, whichever flow the observer watches.
    pub(super) energy: PortEnergy,
    /// The channel carries waves: the observer and the controller work on
    /// them ([`PassivityObserver::observe_waves`]).
    waves: bool,
    /// This tick's wave powers, `(½uᵀu` of the wave sent, `½vᵀv` of the wave
    /// used`)` (W).
    wave_power: (f64, f64),
    /// Ticks sent so far.
    pub(super) index: u64,
    /// The filtered rate of this tick, the law's (rad/s).
    pub(super) velocity: JointVector<N>,
    /// The port's flow this tick, the observer's (rad/s).
    flow: JointVector<N>,
    /// This tick's encoders were differentiated ([`Port::sense`]) and not
    /// yet accounted ([`Port::account`]).
    sensed: bool,
}

impl<const N: usize> Port<N> {
    /// The port of a law with settings `s` whose encoders are differentiated
    /// with the time constant `velocity_filter` (s).
    pub(super) fn new(s: &SchemeSettings<N>, velocity_filter: f64) -> Self {
        Self {
            derivative: FilteredDerivative::new(JointVector::repeat(velocity_filter)),
            flow_derivative: FilteredDerivative::new(JointVector::repeat(PORT_FLOW_FILTER)),
            observer: PassivityObserver::new(s.passivity),
            controller: s
                .passivity_controller
                .map(|max_damping| PassivityController { max_damping }),
            energy: PortEnergy::default(),
            waves: s.scheme.uses_waves(),
            wave_power: (0.0, 0.0),
            index: 0,
            velocity: JointVector::zeros(),
            flow: JointVector::zeros(),
            sensed: false,
        }
    }

    /// Restart the velocity filter (teleoperation starts).
    pub(super) fn reset(&mut self) {
        self.derivative.reset();
        self.flow_derivative.reset();
        self.sensed = false;
    }

    /// Differentiate this tick's encoder reading `q` (rad).
    pub(super) fn sense(&mut self, q: &JointVector<N>, dt: f64) -> JointVector<N> {
        self.velocity = self.derivative.step(q, dt);
        self.flow = self.flow_derivative.step(q, dt);
        self.sensed = true;
        self.velocity
    }

    /// [`Port::sense`] unless this tick's reading was already taken: a
    /// follower that tracks the leader (`tsmcspo-impedance`) runs no law
    /// command, and its port's flow is only differentiated when its packet
    /// is made.
    pub(super) fn sense_once(&mut self, q: &JointVector<N>, dt: f64) {
        if !self.sensed {
            self.sense(q, dt);
        }
    }

    /// The channel torque `torque` (channel → device) after the passivity
    /// controller, if any: `τ − α q̇` with the least `α ≥ 0` that keeps the
    /// observed energy non-negative (Hannaford & Ryu).
    /// On a wave channel the torque is left alone: the controller acts on
    /// the incoming wave instead ([`Port::passive_wave`]).
    pub(super) fn passive(&self, torque: &JointVector<N>, dt: f64) -> JointVector<N> {
        match &self.controller {
            Some(pc) if !self.waves => pc.impedance(&self.observer, torque, &self.flow, dt),
            _ => *torque,
        }
    }

    /// The incoming wave `v` (√W) after the passivity controller, if any,
    /// on a wave channel: scaled to the energy the observer has available.
    pub(super) fn passive_wave(&self, v: &JointVector<N>, dt: f64) -> JointVector<N> {
        match &self.controller {
            Some(pc) if self.waves => pc.wave(&self.observer, v, dt),
            _ => *v,
        }
    }

    /// This tick's waves on a wave channel: `sent` (√W, after the outgoing
    /// filter: what the packet carries) and `used` (√W, what the transform
    /// took in).
    pub(super) fn waves(&mut self, sent: &JointVector<N>, used: &JointVector<N>) {
        self.wave_power = (0.5 * sent.norm_squared(), 0.5 * used.norm_squared());
    }

    /// Record this tick's channel power `torque · q̇` (W, `q̇` the port's
    /// flow) and, on a wave channel, its wave powers ([`Port::waves`]) for
    /// the observer, and count the tick; returns the packet index.
    pub(super) fn account(&mut self, torque: &JointVector<N>, dt: f64) -> u64 {
        self.sensed = false;
        let power = torque.dot(&self.flow);
        self.energy.add(power, dt);
        if self.waves {
            let (sent, used) = self.wave_power;
            self.observer.observe_waves(sent, used, dt);
        } else {
            self.observer.observe(power, dt);
        }
        self.index += 1;
        self.index
    }
}
