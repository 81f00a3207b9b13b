//! Leader impedance controller with an operator-torque observer (eqs 36, 38 of 000).

use crate::error::{check_range, ControlError};
use crate::impedance::TargetImpedance;
use crate::reaction::operator_torque;
use crate::spo::{Spo, SpoEstimate, SpoGains};
use crate::JointVector;

/// Nominal leader device model of eq 36, `J_m θ̈ + B_m θ̇ = u_m + τ_h`, and its limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderModel<const N: usize> {
    /// Nominal inertia `J_m` (kg·m²), > 0.
    pub inertia: JointVector<N>,
    /// Nominal viscous damping `B_m` (N·m·s/rad), ≥ 0.
    pub damping: JointVector<N>,
    /// Motor torque limit (N·m), > 0: commands are clamped to ±limit.
    pub torque_limit: JointVector<N>,
}

impl<const N: usize> LeaderModel<N> {
    /// Check ranges.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for the first parameter out of range.
    pub fn validate(&self) -> Result<(), ControlError> {
        for j in 0..N {
            check_range(j, "inertia", self.inertia[j], 1e-6, 1e4)?;
            check_range(j, "damping", self.damping[j], 0.0, 1e5)?;
            check_range(j, "torque_limit", self.torque_limit[j], 1e-6, 1e5)?;
        }
        Ok(())
    }
}

/// Output of one leader tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderOutput<const N: usize> {
    /// Motor torque to apply (N·m), already within the torque limit.
    pub torque: JointVector<N>,
    /// Estimated operator torque `τ̂_h` (N·m).
    pub operator_torque: JointVector<N>,
    /// Velocity estimate sent to the follower as `ẋ_m` (rad/s): the rate of
    /// the observer's position estimate, `x̂̇1 = x̂2 − k1 sat(x̃1)` (eq 15),
    /// not `x̂2`. While the hand torque ramps (pressing on, or letting go of,
    /// a wall), `ψ = τ_h/J_m` ramps fast on a light leader, and a triple-pole
    /// observer then holds `x̂2` off the true velocity by `3 ψ̇/λd²` (the DC
    /// gain of eq 27's `R(p)/p`), 0.15 rad/s in `ee-contact`; `x̂̇1` has no
    /// such bias. Sent as `x̂2`, that bias made the follower track a leader
    /// moving into the wall while it was being pulled away.
    pub velocity: JointVector<N>,
    /// Observer estimates at this tick.
    pub estimate: SpoEstimate<N>,
    /// Whether any joint's command was clamped to its limit.
    pub saturated: bool,
}

/// Leader controller: SPO for `θ̂, θ̂̇, τ̂_h`, then eq 38.
#[derive(Debug, Clone)]
pub struct LeaderController<const N: usize> {
    model: LeaderModel<N>,
    impedance: TargetImpedance<N>,
    spo: Spo<N>,
    /// `ū` applied since the last tick; the observer is advanced with it at
    /// the next tick, over the measured time between the two.
    pending: Option<JointVector<N>>,
}

impl<const N: usize> LeaderController<N> {
    /// Build the controller.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] if a model or impedance parameter is out of range.
    pub fn new(
        model: LeaderModel<N>,
        impedance: TargetImpedance<N>,
        spo: SpoGains<N>,
    ) -> Result<Self, ControlError> {
        model.validate()?;
        impedance.validate()?;
        Ok(Self {
            model,
            impedance,
            spo: Spo::new(spo),
            pending: None,
        })
    }

    /// The target impedance in use.
    pub fn impedance(&self) -> &TargetImpedance<N> {
        &self.impedance
    }

    /// Use the target impedance `z` of eq 38 from the next tick on (a
    /// run-time change, ramped by the caller); the observer is untouched.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for a parameter out of range; `z` is
    /// then not used.
    pub fn set_impedance(&mut self, z: TargetImpedance<N>) -> Result<(), ControlError> {
        z.validate()?;
        self.impedance = z;
        Ok(())
    }

    /// Forget observer state.
    pub fn reset(&mut self) {
        self.spo.reset();
        self.pending = None;
    }

    /// One tick: measured position `theta` (rad) and the latest estimated
    /// reaction torque from the follower `tau_e` (N·m); `dt` (s), the true
    /// time since the previous tick, over which the observer is first
    /// advanced with the previous tick's `ū` ([`crate::spo::Spo::propagate`]).
    ///
    /// Eq 38 (with `k_f τ̂_e` for the printed `k_f ê_e`, ERRATA 9):
    /// `u_m = (B_m − J_m/J_d B_d) θ̂̇ + (J_m/J_d − 1) τ̂_h − J_m/J_d (k_f τ̂_e + K θ̂)`.
    /// The observer is advanced with the torque actually applied (after the
    /// limit), mapped by the inverse of eq 36: `α3 ū = (u_m − B_m θ̂̇)/J_m`.
    pub fn step(
        &mut self,
        theta: &JointVector<N>,
        tau_e: &JointVector<N>,
        dt: f64,
    ) -> LeaderOutput<N> {
        if let Some(u) = &self.pending {
            self.spo.propagate(u, dt);
        }
        let est = self.spo.observe(theta);
        let tau_h = operator_torque(&self.model.inertia, &est.perturbation);
        let (m, z) = (&self.model, &self.impedance);
        let mut torque = JointVector::zeros();
        let mut ubar = JointVector::zeros();
        let mut saturated = false;
        for j in 0..N {
            let ratio = m.inertia[j] / z.inertia[j];
            let u = (m.damping[j] - ratio * z.damping[j]) * est.velocity[j]
                + (ratio - 1.0) * tau_h[j]
                - ratio * (z.force_gain[j] * tau_e[j] + z.stiffness[j] * est.position[j]);
            let lim = m.torque_limit[j];
            // A non-finite command is passed on for the station to fault on
            // (replacing it by 0 left the device limp with no fault raised).
            let applied = if u.is_finite() { u.clamp(-lim, lim) } else { u };
            saturated |= applied != u;
            torque[j] = applied;
            let alpha3 = self.spo.gains().alpha3[j];
            let ub = (applied - m.damping[j] * est.velocity[j]) / (m.inertia[j] * alpha3);
            ubar[j] = if ub.is_finite() { ub } else { 0.0 };
        }
        let g = self.spo.gains();
        let velocity = JointVector::from_fn(|j, _| {
            est.velocity[j] - g.k1[j] * crate::math::sat(est.position_error[j], g.eps0[j])
        });
        self.pending = Some(ubar);
        LeaderOutput {
            torque,
            operator_torque: tau_h,
            velocity,
            estimate: est,
            saturated,
        }
    }

    /// One tick of another scheme's law ([`crate::scheme::bilateral`]): the
    /// same observer as [`step`](Self::step), but the motor torque is
    /// `law(estimate, τ̂_h)` (N·m) in place of eq 38, clamped to the limit;
    /// the observer is advanced with the torque applied, as in `step`.
    pub fn step_torque(
        &mut self,
        theta: &JointVector<N>,
        dt: f64,
        law: impl FnOnce(&SpoEstimate<N>, &JointVector<N>) -> JointVector<N>,
    ) -> LeaderOutput<N> {
        let est = self.spo.observe(theta);
        let tau_h = operator_torque(&self.model.inertia, &est.perturbation);
        let wanted = law(&est, &tau_h);
        let m = &self.model;
        let mut torque = JointVector::zeros();
        let mut ubar = JointVector::zeros();
        let mut saturated = false;
        for j in 0..N {
            let u = wanted[j];
            let lim = m.torque_limit[j];
            let applied = if u.is_finite() { u.clamp(-lim, lim) } else { u };
            saturated |= applied != u;
            torque[j] = applied;
            let alpha3 = self.spo.gains().alpha3[j];
            let ub = (applied - m.damping[j] * est.velocity[j]) / (m.inertia[j] * alpha3);
            ubar[j] = if ub.is_finite() { ub } else { 0.0 };
        }
        let g = self.spo.gains();
        let velocity = JointVector::from_fn(|j, _| {
            est.velocity[j] - g.k1[j] * crate::math::sat(est.position_error[j], g.eps0[j])
        });
        self.spo.advance(&ubar, dt);
        LeaderOutput {
            torque,
            operator_torque: tau_h,
            velocity,
            estimate: est,
            saturated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;

    /// Eqs 36 + 38 with exact `θ, θ̇, τ_h` give `J_d θ̈ + B_d θ̇ + K θ = τ_h − k_f τ_e`.
    /// Checked by evaluating eq 38 with exact signals and substituting into eq 36.
    #[test]
    fn eq36_and_eq38_give_the_target_impedance() {
        let (jm, bm) = (0.02, 0.3);
        let z = TargetImpedance::<1> {
            inertia: Vector1::new(0.1),
            damping: Vector1::new(2.0),
            stiffness: Vector1::new(5.0),
            force_gain: Vector1::new(0.05),
        };
        for &(th, thd, tau_h, tau_e) in &[
            (0.3, -1.2, 2.0, 40.0),
            (-1.0, 0.5, -0.7, 0.0),
            (0.0, 0.0, 1.0, -10.0),
        ] {
            let ratio = jm / z.inertia[0];
            let u = (bm - ratio * z.damping[0]) * thd + (ratio - 1.0) * tau_h
                - ratio * (z.force_gain[0] * tau_e + z.stiffness[0] * th);
            // eq 36 solved for θ̈
            let thdd = (u + tau_h - bm * thd) / jm;
            let lhs = z.inertia[0] * thdd + z.damping[0] * thd + z.stiffness[0] * th;
            let rhs = tau_h - z.force_gain[0] * tau_e;
            assert!((lhs - rhs).abs() < 1e-9, "{lhs} vs {rhs}");
            // the controller computes the same u from the same (exact) signals
            let acc = z.acceleration(
                &Vector1::new(th),
                &Vector1::new(thd),
                &Vector1::new(tau_h),
                &Vector1::new(tau_e),
            )[0];
            assert!((acc - thdd).abs() < 1e-9);
        }
    }

    /// A 1-joint leader of 0.02 kg·m², 0.3 N·m·s/rad and 50 N·m, and its
    /// target impedance.
    fn one_joint() -> (LeaderModel<1>, TargetImpedance<1>) {
        let model = LeaderModel {
            inertia: Vector1::new(0.02),
            damping: Vector1::new(0.3),
            torque_limit: Vector1::new(50.0),
        };
        let z = TargetImpedance {
            inertia: Vector1::new(0.05),
            damping: Vector1::new(1.0),
            stiffness: Vector1::new(4.0),
            force_gain: Vector1::new(0.1),
        };
        (model, z)
    }

    /// Closed loop with the observer in it: a leader of exactly the nominal model,
    /// pushed by a constant operator torque, settles where the target impedance says,
    /// `θ = (τ_h − k_f τ_e)/K`, and the observer recovers `τ_h`.
    #[test]
    fn closed_loop_settles_at_the_impedance_equilibrium() {
        let (model, z) = one_joint();
        let dt = 1e-3;
        let spo = SpoGains::from_pole(Vector1::new(60.0), Vector1::new(0.1), dt).unwrap();
        let mut c = LeaderController::new(model, z, spo).unwrap();
        let (tau_h, tau_e) = (2.0, 8.0);
        let (mut th, mut thd) = (0.0f64, 0.0f64);
        let mut out = None;
        for _ in 0..20_000 {
            let o = c.step(&Vector1::new(th), &Vector1::new(tau_e), dt);
            // plant of eq 36, integrated finely
            for _ in 0..10 {
                let thdd = (o.torque[0] + tau_h - 0.3 * thd) / 0.02;
                thd += thdd * dt / 10.0;
                th += thd * dt / 10.0;
            }
            out = Some(o);
        }
        let o = out.unwrap();
        let expected = (tau_h - 0.1 * tau_e) / 4.0;
        assert!((th - expected).abs() < 1e-3, "{th} vs {expected}");
        assert!((o.operator_torque[0] - tau_h).abs() < 1e-2 * tau_h);
    }

    /// A non-finite eq 38 (here from a NaN reaction torque) is passed on
    /// for the station to fault on, not replaced by 0 (which left the
    /// device limp with no fault raised), and the observer is spared.
    #[test]
    fn a_non_finite_eq38_reaches_the_station() {
        let (model, z) = one_joint();
        let spo = SpoGains::from_pole(Vector1::new(60.0), Vector1::new(0.1), 1e-3).unwrap();
        let mut c = LeaderController::new(model, z, spo).unwrap();
        let o = c.step(&Vector1::new(0.0), &Vector1::new(f64::NAN), 1e-3);
        assert!(o.torque[0].is_nan(), "{}", o.torque[0]);
        let o = c.step(&Vector1::new(0.0), &Vector1::new(0.0), 1e-3);
        assert!(o.torque[0].is_finite(), "the observer kept no NaN");
    }
}
