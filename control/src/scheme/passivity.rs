//! Time-domain passivity (Hannaford & Ryu, IEEE T-RA 18(1), 2002), with the
//! energies split per port so that each side can check the channel on its own
//! across a delay (Ryu, Artigas & Preusche, IEEE T-RO 26(1), 2010).
//!
//! Each side measures the power that flows from the bilateral channel (the
//! scheme's laws and the network between them) into its own device,
//! `P = τ · q̇` with `τ` the torque the scheme applies to the device, and
//! accumulates it by direction: [`PortEnergy::input`] is what the device put
//! into the channel, [`PortEnergy::output`] what the channel gave the device.
//! The channel as a whole is passive when
//! `E_in,m + E_in,s − E_out,m − E_out,s ≥ 0`. A sufficient condition each side
//! can check with the other's input energy as it arrives (delayed by `T`) is
//! `E_obs = E_in,remote(t − T) − E_out,local(t) ≥ 0` ([`PassivityObserver`]):
//! the channel must never hand this device more energy than the other device
//! has put in.
//!
//! Splitting the port power by its sign is one way to tell the two
//! directions of flow apart, and a conservative one: energy a side put in and
//! got back from storage on its own side of the channel (its local
//! controller's integral, a wave reflected by the far end) counts as coming
//! from the other side. A passive wave channel then reads negative (the
//! `schemes_1dof` test `the_split_observer_is_conservative`, and in CI the
//! wave integral over a lossy UDP link, −8.18 J). Where the channel carries
//! waves the direction of flow is explicit, `P = ½uᵀu − ½vᵀv` at each port
//! (001 eq 1.8), so the wave schemes observe the waves instead
//! ([`PassivityObserver::observe_waves`]): the input is the energy of the
//! wave a side sends, `∫½uᵀu dt`, the output that of the wave its transform
//! uses, `∫½vᵀv dt`, and `E_obs = E_sent,remote(t − T) − E_used,local(t)`
//! is the energy balance of the communication channel itself (link, loss,
//! reordering, the receivers' filters and FIFOs), split by direction as the
//! waves themselves split it. Both observers ≥ 0 make
//! the two-port passive: each port's power is `½u_raw² − ½v²`, and the
//! outgoing low-pass filter (gain ≤ 1) only lowers `∫½u²` between the raw and
//! the sent wave; the slave's PI between `ẋ_sd` and `ẋ_s` is a passive
//! spring-damper that starts empty.
//!
//! The passivity controller ([`PassivityController`]) adds the least
//! damping that brings `E_obs` back to zero when it goes negative: on a port
//! that outputs a force (impedance causality) a damping force `α q̇`, on a
//! port that outputs a velocity (admittance causality) a velocity `β F`; on
//! a wave channel it scales the wave used down to the energy available
//! ([`PassivityController::wave`]).
//! A streak of negative `E_obs` longer than a configured number of ticks is a
//! fault ([`PassivityObserver::violation`]).

use crate::JointVector;

/// Energy through one port, split by direction (J, both non-decreasing).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PortEnergy {
    /// Energy the local device put into the channel (J).
    pub input: f64,
    /// Energy the channel gave the local device (J).
    pub output: f64,
}

impl PortEnergy {
    /// Add the power `power` (W) from the channel into the device over `dt` (s).
    pub fn add(&mut self, power: f64, dt: f64) {
        if power > 0.0 {
            self.output += power * dt;
        } else {
            self.input -= power * dt;
        }
    }

    /// Net energy the device put in (J).
    pub fn net_input(&self) -> f64 {
        self.input - self.output
    }
}

/// How many ticks of negative observed energy make a fault, and how negative
/// counts (J), so that round-off does not.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassivityLimits {
    /// Observed energy below `−tolerance` counts as negative (J).
    pub tolerance: f64,
    /// Consecutive negative ticks that are a fault; 0 disables the fault.
    pub max_streak: u32,
}

/// One side's passivity observer (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassivityObserver {
    limits: PassivityLimits,
    local: PortEnergy,
    remote_input: f64,
    observed: f64,
    lowest: f64,
    streak: u32,
}

/// A negative-energy streak past its limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassivityViolation {
    /// Observed energy when the streak reached the limit (J, negative).
    pub energy: f64,
    /// Length of the streak (ticks).
    pub ticks: u32,
}

impl PassivityObserver {
    /// An observer at zero energy.
    pub fn new(limits: PassivityLimits) -> Self {
        Self {
            limits,
            local: PortEnergy::default(),
            remote_input: 0.0,
            observed: 0.0,
            lowest: 0.0,
            streak: 0,
        }
    }

    /// Back to zero (a new session).
    pub fn reset(&mut self) {
        *self = Self::new(self.limits);
    }

    /// The other side's input energy as carried by its latest message (J).
    /// It only grows; an older (reordered or duplicated) value is ignored, and
    /// so is one that is not finite.
    pub fn receive(&mut self, remote_input: f64) {
        if remote_input.is_finite() && remote_input > self.remote_input {
            self.remote_input = remote_input;
        }
    }

    /// This tick's energy observed before the power `power` (W, channel → device)
    /// is applied for `dt` (s): what [`PassivityController`] needs to decide.
    pub fn predict(&self, power: f64, dt: f64) -> f64 {
        let mut next = self.local;
        next.add(power, dt);
        self.remote_input - next.output
    }

    /// Record this tick's power (W, channel → device) over `dt` (s), after any
    /// passivity control, and return the observed energy `E_obs` (J).
    pub fn observe(&mut self, power: f64, dt: f64) -> f64 {
        self.local.add(power, dt);
        self.update()
    }

    /// Record this tick's wave powers on a wave channel (see the module
    /// documentation): `sent = ½uᵀu` of the wave this side sends and
    /// `used = ½vᵀv` of the wave its transform used (W, both ≥ 0), over `dt`
    /// (s); returns `E_obs` (J). A non-finite power is not recorded.
    pub fn observe_waves(&mut self, sent: f64, used: f64, dt: f64) -> f64 {
        if sent.is_finite() && used.is_finite() {
            self.local.input += sent.max(0.0) * dt;
            self.local.output += used.max(0.0) * dt;
        }
        self.update()
    }

    /// The energy the channel may still hand this side (J): the other side's
    /// input as last received less this side's output, `E_obs` before this
    /// tick's output.
    pub fn available(&self) -> f64 {
        self.remote_input - self.local.output
    }

    fn update(&mut self) -> f64 {
        self.observed = self.remote_input - self.local.output;
        self.lowest = self.lowest.min(self.observed);
        if self.observed < -self.limits.tolerance {
            self.streak = self.streak.saturating_add(1);
        } else {
            self.streak = 0;
        }
        self.observed
    }

    /// The streak fault, once the streak has reached its limit.
    pub fn violation(&self) -> Option<PassivityViolation> {
        (self.limits.max_streak > 0 && self.streak >= self.limits.max_streak).then_some(
            PassivityViolation {
                energy: self.observed,
                ticks: self.streak,
            },
        )
    }

    /// This side's port energies (the input is what it sends to the other side).
    pub fn local(&self) -> PortEnergy {
        self.local
    }

    /// The latest observed energy (J).
    pub fn observed(&self) -> f64 {
        self.observed
    }

    /// The lowest observed energy so far (J).
    pub fn lowest(&self) -> f64 {
        self.lowest
    }
}

/// The passivity controller: the least damping that keeps `E_obs ≥ 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassivityController {
    /// Largest damping it may add per joint (N·m·s/rad for impedance ports,
    /// rad/(N·m·s) for admittance ports), so that a velocity near zero cannot
    /// ask for an unbounded force.
    pub max_damping: f64,
}

impl PassivityController {
    /// Impedance causality (the port outputs the torque `torque` on a device
    /// moving at `velocity`): the corrected torque `τ − α q̇`, `α ≥ 0`, that
    /// brings the energy the observer predicts back to zero where it can.
    pub fn impedance<const N: usize>(
        &self,
        observer: &PassivityObserver,
        torque: &JointVector<N>,
        velocity: &JointVector<N>,
        dt: f64,
    ) -> JointVector<N> {
        let e = observer.predict(torque.dot(velocity), dt);
        let v2 = velocity.norm_squared();
        if e >= 0.0 || v2 * dt <= 0.0 {
            return *torque;
        }
        let alpha = (-e / (dt * v2)).min(self.max_damping);
        torque - alpha * velocity
    }

    /// A wave channel: the wave `v` (√W) this side's transform is about to
    /// use for `dt` (s), scaled down so that its energy `½vᵀv dt` does not
    /// exceed what the observer says is available (zero when nothing is):
    /// the least change that keeps `E_obs ≥ 0` (the passivity controller
    /// moved into the wave domain, where the energy-conserving filter of the
    /// wave integral already works).
    /// `max_damping` does not apply: scaling a wave adds no gain.
    pub fn wave<const N: usize>(
        &self,
        observer: &PassivityObserver,
        v: &JointVector<N>,
        dt: f64,
    ) -> JointVector<N> {
        let want = 0.5 * v.norm_squared() * dt;
        let available = observer.available().max(0.0);
        if want <= available || want.is_nan() {
            return *v;
        }
        v * (available / want).sqrt()
    }

    /// Admittance causality (the port outputs the velocity `velocity` for the
    /// force `force` its local controller applies): the corrected velocity
    /// `ẋ − β F`, `β ≥ 0`.
    pub fn admittance<const N: usize>(
        &self,
        observer: &PassivityObserver,
        force: &JointVector<N>,
        velocity: &JointVector<N>,
        dt: f64,
    ) -> JointVector<N> {
        let e = observer.predict(force.dot(velocity), dt);
        let f2 = force.norm_squared();
        if e >= 0.0 || f2 * dt <= 0.0 {
            return *velocity;
        }
        let beta = (-e / (dt * f2)).min(self.max_damping);
        velocity - beta * force
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;

    const LIMITS: PassivityLimits = PassivityLimits {
        tolerance: 1e-9,
        max_streak: 3,
    };

    #[test]
    fn port_energy_splits_by_direction() {
        let mut p = PortEnergy::default();
        p.add(2.0, 0.5);
        p.add(-3.0, 1.0);
        assert_eq!((p.output, p.input), (1.0, 3.0));
        assert_eq!(p.net_input(), 2.0);
    }

    #[test]
    fn an_output_the_remote_side_never_paid_for_is_a_violation() {
        let mut o = PassivityObserver::new(LIMITS);
        o.receive(0.5);
        // 1 W out for 1 s against 0.5 J in: negative after the first half.
        let mut fault = None;
        for _ in 0..10 {
            o.observe(1.0, 0.1);
            fault = fault.or(o.violation());
        }
        let v = fault.expect("a streak of 3 negative ticks");
        assert_eq!(v.ticks, 3);
        assert!(v.energy < 0.0 && o.lowest() < -0.49);
    }

    #[test]
    fn older_remote_energies_are_ignored() {
        let mut o = PassivityObserver::new(LIMITS);
        o.receive(2.0);
        o.receive(1.0);
        o.receive(f64::NAN);
        assert_eq!(o.observe(0.0, 1e-3), 2.0);
    }

    #[test]
    fn the_controller_damps_exactly_the_deficit() {
        let pc = PassivityController { max_damping: 1e6 };
        let mut o = PassivityObserver::new(LIMITS);
        o.receive(0.1);
        let (v, dt) = (Vector1::new(2.0), 0.1);
        // 1 N·m at 2 rad/s for 0.1 s would hand out 0.2 J against 0.1 J paid.
        let tau = pc.impedance(&o, &Vector1::new(1.0), &v, dt);
        let e = o.observe(tau.dot(&v), dt);
        assert!(e.abs() < 1e-12, "{e}");
        assert!(tau[0] < 1.0 && tau[0] > 0.0, "{tau}");
        // With energy to spare, nothing changes.
        let mut rich = PassivityObserver::new(LIMITS);
        rich.receive(10.0);
        assert_eq!(pc.impedance(&rich, &Vector1::new(1.0), &v, dt)[0], 1.0);
        // Admittance port: the velocity is reduced instead.
        let f = Vector1::new(1.0);
        let xdot = pc.admittance(&o, &f, &Vector1::new(5.0), dt);
        assert!(xdot[0] < 5.0);
    }
}
