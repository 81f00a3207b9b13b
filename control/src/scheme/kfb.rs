//! Kinesthetic-force-based scheme (001 §1.5.3 and §4.2) and Lawrence's
//! four-channel architecture (001 §1.5.4).
//!
//! * [`KfbSlave`]: eq 4.1, a PD on the transmitted position with the
//!   derivative taken of the measured position only, through the filter
//!   `s/(τ_c s + 1)`: `τ = K_p(q_sd − q_s) − K_d s/(τ_c s + 1) q_s`. The master
//!   renders what the follower's force/torque sensor measures,
//!   [`reflect`]: `τ_m = −k_f τ_e` (sign of 000's eq 38: `τ_e` is the torque
//!   the follower exerts on its environment).
//! * [`FourChannel`]: position/velocity and force both ways. Each side runs a
//!   PD towards the other's motion (Lawrence's `C_m`/`C_s` with the motion
//!   channels `C1`, `C4`) and adds the force the other side measured (`C2` on
//!   the master, `C3` on the slave), with optional local force feedback (`C5`,
//!   `C6`). The transparent choice is `C2 = C3 = 1`, `C5 = C6 = 0`
//!   (Lawrence 1993). The follower's force may be its F/T sensor or the SPO's
//!   sensorless `τ̂_e` (000, eqs 45-48); the leader's, a handle sensor or its
//!   observer's `τ̂_h`.

use super::filter::FilteredDerivative;
use super::peb::PdCoupling;
use crate::JointVector;

/// Eq 4.1 of 001 on the follower.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KfbSlave<const N: usize> {
    /// Stiffness `K_p` (N·m/rad).
    pub kp: JointVector<N>,
    /// Damping `K_d` (N·m·s/rad).
    pub kd: JointVector<N>,
    derivative: FilteredDerivative<N>,
}

impl<const N: usize> KfbSlave<N> {
    /// With the derivative filter's time constant `tau_c` (s) per joint.
    pub fn new(kp: JointVector<N>, kd: JointVector<N>, tau_c: JointVector<N>) -> Self {
        Self {
            kp,
            kd,
            derivative: FilteredDerivative::new(tau_c),
        }
    }

    /// Forget the derivative's history.
    pub fn reset(&mut self) {
        self.derivative.reset();
    }

    /// One tick: the torque towards the transmitted position `q_sd` (rad).
    pub fn step(&mut self, q_sd: &JointVector<N>, q_s: &JointVector<N>, dt: f64) -> JointVector<N> {
        let v = self.derivative.step(q_s, dt);
        self.kp.component_mul(&(q_sd - q_s)) - self.kd.component_mul(&v)
    }

    /// The filtered velocity of the last tick (rad/s).
    pub fn velocity(&self) -> JointVector<N> {
        self.derivative.output()
    }
}

/// The KFB master: the sensed reaction torque reflected with gain `k_f`,
/// `τ_m = −k_f τ_e`.
pub fn reflect<const N: usize>(
    force_gain: &JointVector<N>,
    tau_e: &JointVector<N>,
) -> JointVector<N> {
    -force_gain.component_mul(tau_e)
}

/// Table 4.1 of 001: the joint PD gains of the CRS A465 (`K_p` N·m/rad,
/// `K_d` N·m·s/rad, joint angles in radians as the table says).
pub fn table4_1() -> (JointVector<6>, JointVector<6>) {
    (
        JointVector::<6>::from([143.24, 143.24, 143.24, 28.65, 28.65, 17.19]),
        JointVector::<6>::from([2.292, 2.292, 2.292, 0.2865, 0.2865, 0.1146]),
    )
}

/// The velocity filter time constant 001 §4.3 uses on the CRS A465's joints
/// (100 000 effective counts per revolution, little noise): 2 ms.
pub const CRS_VELOCITY_FILTER_S: f64 = 0.002;

/// The four-channel gains of one side (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FourChannel<const N: usize> {
    /// PD towards the other side's motion (`C_m` with `C4` on the master,
    /// `C_s` with `C1` on the slave).
    pub motion: PdCoupling<N>,
    /// Gain on the other side's force (`C2` on the master, `C3` on the slave).
    pub remote_force: JointVector<N>,
    /// Gain on this side's own force (`C6` on the master, `C5` on the slave).
    pub local_force: JointVector<N>,
}

impl<const N: usize> FourChannel<N> {
    /// The master's torque: `PD(q_s − q_m) − C2 τ_e + C6 τ_h`, with `τ_e` the
    /// follower's reaction torque as received and `τ_h` the operator's torque
    /// measured or estimated here.
    pub fn master(
        &self,
        own: (&JointVector<N>, &JointVector<N>),
        remote: (&JointVector<N>, &JointVector<N>),
        tau_e: &JointVector<N>,
        tau_h: &JointVector<N>,
    ) -> JointVector<N> {
        self.motion.torque(own, remote) - self.remote_force.component_mul(tau_e)
            + self.local_force.component_mul(tau_h)
    }

    /// The slave's torque: `PD(q_m − q_s) + C3 τ_h − C5 τ_e`, with `τ_h` the
    /// operator's torque as received and `τ_e` the reaction torque here.
    pub fn slave(
        &self,
        own: (&JointVector<N>, &JointVector<N>),
        remote: (&JointVector<N>, &JointVector<N>),
        tau_h: &JointVector<N>,
        tau_e: &JointVector<N>,
    ) -> JointVector<N> {
        self.motion.torque(own, remote) + self.remote_force.component_mul(tau_h)
            - self.local_force.component_mul(tau_e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;

    #[test]
    fn eq_4_1_with_a_still_slave_is_a_spring() {
        let mut s = KfbSlave::new(
            Vector1::new(143.24),
            Vector1::new(2.292),
            Vector1::new(0.002),
        );
        let dt = 1e-3;
        let mut tau = Vector1::zeros();
        for _ in 0..10 {
            tau = s.step(&Vector1::new(0.1), &Vector1::new(0.02), dt);
        }
        assert!((tau[0] - 143.24 * 0.08).abs() < 1e-9);
    }

    #[test]
    fn the_derivative_acts_on_the_measurement_only() {
        // A step in the transmitted position gives no derivative kick.
        let mut s = KfbSlave::new(Vector1::new(10.0), Vector1::new(1.0), Vector1::new(0.002));
        let dt = 1e-3;
        s.step(&Vector1::zeros(), &Vector1::zeros(), dt);
        let tau = s.step(&Vector1::new(1.0), &Vector1::zeros(), dt);
        assert_eq!(tau[0], 10.0);
        // A slave moving at 1 rad/s is damped by K_d once the filter settles.
        let mut q = 0.0;
        let mut tau = Vector1::zeros();
        for _ in 0..100 {
            q += dt;
            tau = s.step(&Vector1::new(q), &Vector1::new(q), dt);
        }
        assert!((tau[0] + 1.0).abs() < 1e-6, "{tau}");
    }

    #[test]
    fn reflection_opposes_the_reaction() {
        assert_eq!(reflect(&Vector1::new(0.5), &Vector1::new(4.0))[0], -2.0);
    }

    #[test]
    fn transparent_four_channel_cancels_the_coupling_in_contact() {
        // Identical arms, at rest, the slave pressed on a wall with the
        // operator's torque: with C2 = C3 = 1 each side's force channel
        // carries the other's force, so the operator feels exactly τ_e and the
        // slave applies exactly τ_h, whatever the position error.
        let g = FourChannel {
            motion: PdCoupling {
                kp: Vector1::new(100.0),
                kd: Vector1::new(1.0),
            },
            remote_force: Vector1::new(1.0),
            local_force: Vector1::new(0.0),
        };
        let (qm, qs, z) = (Vector1::new(0.1), Vector1::new(0.1), Vector1::zeros());
        let (tau_h, tau_e) = (Vector1::new(3.0), Vector1::new(3.0));
        let tm = g.master((&qm, &z), (&qs, &z), &tau_e, &tau_h);
        let ts = g.slave((&qs, &z), (&qm, &z), &tau_h, &tau_e);
        assert_eq!((tm[0], ts[0]), (-3.0, 3.0));
    }
}
