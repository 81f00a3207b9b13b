//! Position-error-based schemes (001 §1.5.2 and §4.3).
//!
//! * [`PdCoupling`]: eq 1.1, a PD on the position error at each end,
//!   `τ_s = K_p(q_m − q_s) + K_d(q̇_m − q̇_s)`, `τ_m = K_p(q_s − q_m) + K_d(q̇_s − q̇_m)`.
//!   With equal gains and no delay the two torques are equal and opposite
//!   (eq 1.3): the operator feels the slave's inertia and the coupling, not only
//!   the environment.
//! * [`VelocityPi`]: eq 4.3, the PI on the velocity error that 001
//!   implements, `F_s = K_i ∫(ẋ_sd − ẋ_s) + K_pi (ẋ_sd − ẋ_s)`, `F_md = −F_s`.
//!   Its integral is the controller's idea of the position error (001's
//!   Figure 5.4); it drifts from the true error (Figure 5.5) wherever the
//!   integrated velocities differ from the displacements: filtered derivatives,
//!   velocities sampled at one rate and integrated at another, a network that
//!   drops, repeats or delays samples. [`PebForm::PositionCorrected`] removes
//!   the drift the way ERRATA 6 of 001 suggests: the master's position is
//!   transmitted too, and the integral is replaced by the position error it
//!   stands for (a PD on position, with the velocity term of eq 4.3).

use crate::JointVector;

/// Which form of the PI of eq 4.3 the follower runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PebForm {
    /// Eq 4.3 as 001 implements it: the integral of the velocity error (drifts).
    #[default]
    VelocityPi,
    /// The integral replaced by the transmitted position error (no drift).
    PositionCorrected,
}

/// Eq 1.1 of 001: the PD coupling one side applies towards the other.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdCoupling<const N: usize> {
    /// Stiffness `K_p` (N·m/rad).
    pub kp: JointVector<N>,
    /// Damping `K_d` (N·m·s/rad).
    pub kd: JointVector<N>,
}

impl<const N: usize> PdCoupling<N> {
    /// The torque on this side's device (`own`) towards the other's (`other`):
    /// `K_p(q_other − q_own) + K_d(q̇_other − q̇_own)`.
    pub fn torque(
        &self,
        own: (&JointVector<N>, &JointVector<N>),
        other: (&JointVector<N>, &JointVector<N>),
    ) -> JointVector<N> {
        self.kp.component_mul(&(other.0 - own.0)) + self.kd.component_mul(&(other.1 - own.1))
    }
}

/// Eq 4.3 of 001 on the follower: the slave force from the velocity error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocityPi<const N: usize> {
    /// Integral gain `K_i` (N·m/rad).
    pub ki: JointVector<N>,
    /// Proportional gain `K_pi` (N·m·s/rad).
    pub kpi: JointVector<N>,
    form: PebForm,
    integral: JointVector<N>,
}

impl<const N: usize> VelocityPi<N> {
    /// A controller with zero integral.
    pub fn new(ki: JointVector<N>, kpi: JointVector<N>, form: PebForm) -> Self {
        Self {
            ki,
            kpi,
            form,
            integral: JointVector::zeros(),
        }
    }

    /// Zero integral (start of teleoperation, with both arms aligned).
    pub fn reset(&mut self) {
        self.integral = JointVector::zeros();
    }

    /// The position error as the controller sees it (rad): the integral of
    /// the velocity error, or the transmitted position error.
    pub fn position_error(&self) -> JointVector<N> {
        self.integral
    }

    /// One tick: desired velocity `ẋ_sd` and (for the corrected form) desired
    /// position `x_sd` from the master, the slave's own velocity and position;
    /// returns `F_s` (N·m). The leader renders `F_md = −F_s`.
    pub fn step(
        &mut self,
        desired: (&JointVector<N>, &JointVector<N>),
        actual: (&JointVector<N>, &JointVector<N>),
        dt: f64,
    ) -> JointVector<N> {
        let (x_sd, v_sd) = desired;
        let (x_s, v_s) = actual;
        let ev = v_sd - v_s;
        self.integral = match self.form {
            PebForm::VelocityPi => self.integral + ev * dt,
            PebForm::PositionCorrected => x_sd - x_s,
        };
        self.ki.component_mul(&self.integral) + self.kpi.component_mul(&ev)
    }

    /// The controller as an affine map of this tick's desired velocity,
    /// `F_s = diag(gain) ẋ_sd + offset`, for a wave slave that solves it with
    /// the wave transform ([`super::wave::WaveSlave::step_affine`]); then
    /// [`commit`](Self::commit) the velocity it chose. Velocity form only: the
    /// wave slave has no desired position.
    pub fn affine(&self, velocity: &JointVector<N>, dt: f64) -> (JointVector<N>, JointVector<N>) {
        let gain = self.kpi + self.ki * dt;
        let offset = self.ki.component_mul(&self.integral) - gain.component_mul(velocity);
        (gain, offset)
    }

    /// Advance the integral by the tick that [`affine`](Self::affine) solved.
    pub fn commit(
        &mut self,
        desired_velocity: &JointVector<N>,
        velocity: &JointVector<N>,
        dt: f64,
    ) {
        self.integral += (desired_velocity - velocity) * dt;
    }
}

/// Table 4.2 of 001 in SI for the six Cartesian DOF (x, y, z, φ, θ, ψ):
/// `(K_i, K_pi)`. The translational gains are per cm/s in the table
/// (`K_i = 30` N/cm, `K_pi = 0.3` N·s/cm), i.e. 3000 N/m and 30 N·s/m; the
/// rotational ones are per rad/s as printed.
pub fn table4_2() -> (JointVector<6>, JointVector<6>) {
    (
        JointVector::<6>::from([3000.0, 3000.0, 3000.0, 5000.0, 2500.0, 2500.0]),
        JointVector::<6>::from([30.0, 30.0, 30.0, 200.0, 100.0, 100.0]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Vector1, Vector3};

    #[test]
    fn equal_gains_give_equal_and_opposite_torques() {
        // Eq 1.3 of 001.
        let c = PdCoupling {
            kp: Vector3::new(100.0, 200.0, 50.0),
            kd: Vector3::new(5.0, 10.0, 2.0),
        };
        let m = (Vector3::new(0.1, -0.2, 0.3), Vector3::new(1.0, 0.0, -1.0));
        let s = (Vector3::new(0.0, 0.1, 0.2), Vector3::new(0.5, 0.2, 0.0));
        let tau_s = c.torque((&s.0, &s.1), (&m.0, &m.1));
        let tau_m = c.torque((&m.0, &m.1), (&s.0, &s.1));
        assert!((tau_s + tau_m).abs().max() < 1e-12);
        assert!((tau_s[0] - (100.0 * 0.1 + 5.0 * 0.5)).abs() < 1e-12);
    }

    /// The master moves 0.5 rad in 10 s; one velocity sample in 10 is lost
    /// on the way and the slave, with no new sample, takes zero velocity for
    /// that tick (a safety-minded link that never extrapolates). Returns the
    /// true error `x_m − x_s` at the end (rad).
    fn drift(form: PebForm) -> f64 {
        let dt = 1e-3;
        let mut pi = VelocityPi::new(Vector1::new(3000.0), Vector1::new(30.0), form);
        let (mut xs, mut vs) = (0.0f64, 0.0f64);
        let mut last_x = 0.0;
        let ticks = 10_000;
        for k in 1..=ticks {
            let (x, v) = (0.05 * k as f64 * dt, 0.05);
            let (x_seen, v_seen) = if k % 10 == 0 { (last_x, 0.0) } else { (x, v) };
            last_x = x_seen;
            let f = pi.step(
                (&Vector1::new(x_seen), &Vector1::new(v_seen)),
                (&Vector1::new(xs), &Vector1::new(vs)),
                dt,
            );
            // A unit inertia driven by the controller (semi-implicit Euler).
            vs += f[0] * dt;
            xs += vs * dt;
        }
        (0.05 * ticks as f64 * dt - xs).abs()
    }

    #[test]
    fn the_velocity_form_drifts_and_the_corrected_form_does_not() {
        let pi = drift(PebForm::VelocityPi);
        let pc = drift(PebForm::PositionCorrected);
        // The velocity integral has lost the master's travel in every lost
        // sample, a tenth of 0.5 rad; the corrected form only lags.
        assert!((pi - 0.05).abs() < 0.005, "velocity PI drifted {pi} rad");
        assert!(pc < 1e-3, "corrected form {pc} rad");
    }

    #[test]
    fn the_affine_form_matches_the_step() {
        let mut a = VelocityPi::new(Vector1::new(50.0), Vector1::new(3.0), PebForm::VelocityPi);
        let mut b = a;
        let (dt, v, vsd) = (1e-3, Vector1::new(0.2), Vector1::new(0.5));
        let f = a.step((&Vector1::zeros(), &vsd), (&Vector1::zeros(), &v), dt);
        let (g, o) = b.affine(&v, dt);
        b.commit(&vsd, &v, dt);
        assert!((g.component_mul(&vsd) + o - f).abs().max() < 1e-12);
        assert_eq!(a.position_error(), b.position_error());
    }
}
