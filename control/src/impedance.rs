//! Target impedance of the leader (eqs 36-38 of 000, ERRATA 8/9).
//!
//! The leader is made to behave as `J_d θ̈ + B_d θ̇ + K θ = τ_h − k_f τ_e`:
//! the operator torque `τ_h` drives a mass-spring-damper that the follower's
//! reaction torque `τ_e`, scaled by the force-reflection gain `k_f`, pushes back.

use crate::error::{check_range, ControlError};
use crate::JointVector;

/// Target impedance parameters per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetImpedance<const N: usize> {
    /// Target inertia `J_d` (kg·m²), > 0.
    pub inertia: JointVector<N>,
    /// Target damping `B_d` (N·m·s/rad), ≥ 0.
    pub damping: JointVector<N>,
    /// Target stiffness `K` (N·m/rad), ≥ 0.
    pub stiffness: JointVector<N>,
    /// Force-reflection gain `k_f` (dimensionless: leader N·m per follower N·m), ≥ 0.
    pub force_gain: JointVector<N>,
}

impl<const N: usize> TargetImpedance<N> {
    /// Check ranges.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for the first parameter out of range.
    pub fn validate(&self) -> Result<(), ControlError> {
        for j in 0..N {
            check_range(j, "inertia", self.inertia[j], 1e-6, 1e4)?;
            check_range(j, "damping", self.damping[j], 0.0, 1e5)?;
            check_range(j, "stiffness", self.stiffness[j], 0.0, 1e6)?;
            check_range(j, "force_gain", self.force_gain[j], 0.0, 10.0)?;
        }
        Ok(())
    }

    /// The target impedance's acceleration (rad/s²), from eq 38 rearranged:
    /// `θ̈ = J_d⁻¹ (τ_h − k_f τ_e − B_d θ̇ − K θ)`.
    pub fn acceleration(
        &self,
        position: &JointVector<N>,
        velocity: &JointVector<N>,
        tau_h: &JointVector<N>,
        tau_e: &JointVector<N>,
    ) -> JointVector<N> {
        JointVector::from_fn(|j, _| {
            (tau_h[j]
                - self.force_gain[j] * tau_e[j]
                - self.damping[j] * velocity[j]
                - self.stiffness[j] * position[j])
                / self.inertia[j]
        })
    }
}

impl<const N: usize> TargetImpedance<N> {
    /// Refuse a target inertia that a lighter-than-nominal follower would make
    /// negative.
    ///
    /// The SPO's estimate is `τ̂_e = −J_n ψ̂` (eq 47), and ψ holds every model
    /// error, so with the true joint inertia `J` it carries
    /// `τ̂_e = τ_e + (J − J_n) θ̈` besides the other errors (see
    /// [`crate::reaction`]). The leader's eq 38 puts `k_f τ̂_e` into its target
    /// impedance, and the follower tracks the leader (`θ̈ ≈ θ̈_m`), so the
    /// leader behaves as
    /// `(J_d + k_f (J − J_n)) θ̈_m + B_d θ̇_m + K θ_m = τ_h − k_f τ_e`.
    /// A plant lighter than its model (`J < J_n`) subtracts from `J_d`; once
    /// the sum is negative, the impedance has a real unstable pole (the
    /// follower's own feed-forward of eq 41, which contains the same
    /// `−k_f τ̂_e / J_d`, closes the same loop inside one tick: its coefficient
    /// on `ψ̂` is `k_f J_n / J_d − 1`). If the true inertia of joint `j` is
    /// at least `(1 − ρ)` times the nominal one at every pose, stability needs
    /// `J_d > k_f ρ max_θ J_n(θ)`; this is checked here. `max_inertia` is
    /// the largest nominal diagonal inertia over the joints' travel (kg·m²),
    /// `uncertainty` is `ρ` (0 disables the check).
    ///
    /// # Errors
    /// [`ControlError::ReflectedInertia`] for the first joint that fails.
    pub fn check_reflected_inertia(
        &self,
        max_inertia: &JointVector<N>,
        uncertainty: f64,
    ) -> Result<(), ControlError> {
        for j in 0..N {
            let bound = self.force_gain[j] * uncertainty * max_inertia[j];
            if self.inertia[j].partial_cmp(&bound) != Some(core::cmp::Ordering::Greater) {
                return Err(ControlError::ReflectedInertia {
                    joint: j,
                    target_inertia: self.inertia[j],
                    bound,
                });
            }
        }
        Ok(())
    }
}

impl<const N: usize> TargetImpedance<N> {
    /// Least target damping `B_d` (N·m·s/rad) per joint for which a contact
    /// of joint stiffness `contact_stiffness` (N·m/rad: the wall's N/m times
    /// the joint's lever arm squared) reflected through `k_f` with a delay
    /// `delay` (s) stays damped: `B_d ≥ k_f K_c T_d`.
    ///
    /// Derivation: the follower tracks the leader, so on the wall the leader
    /// feels `k_f τ_e = k_f K_c θ_m` late by the loop's delay `T_d` (link
    /// both ways, sensing, the estimate's lag). For `ω T_d ≪ 1`,
    /// `K e^{−s T_d} ≈ K − K T_d s`: the delayed spring adds the negative
    /// damping `k_f K_c T_d`, which eq 38's `B_d` must exceed (the continuous
    /// form of Colgate and Schenkel's `b > K T/2` for a sampled wall). A
    /// stiffness and delay are design values of the installation; this
    /// crate's defaults are derived in `runtime/src/config/control.rs`.
    /// Without it (the old 2 / 2 / 0.6), once `τ̂_e` saw the contact the
    /// stiff wall rang at 6-16 Hz in `ee-contact`.
    pub fn contact_damping_bound(
        &self,
        contact_stiffness: &JointVector<N>,
        delay: f64,
    ) -> JointVector<N> {
        JointVector::from_fn(|j, _| self.force_gain[j] * contact_stiffness[j] * delay)
    }
}

/// How the follower uses the leader's target impedance as desired acceleration.
///
/// Eq 41 of 000 adds `+J_d⁻¹(B_d ẋ_m + K x_m − τ̂_h + k_f τ̂_e)`, which is minus
/// the target acceleration (ERRATA 8). `teleop sim` can run either sign so the
/// difference can be measured, or the leader's measured acceleration instead.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ImpedanceFeedforward {
    /// The leader's measured acceleration: the rate of the received `ẋ_m`
    /// through a first-order filter of [`LEADER_RATE_TIME_CONSTANT`]. A
    /// departure from eq 41: the target-impedance acceleration is what the
    /// leader would do if its eq 38 held exactly, but on the leader the
    /// realised acceleration differs from it by `(τ_h − τ̂_h)/J_m`, and a
    /// 0.1 N·m lag of `τ̂_h` while the hand lets go of a wall is 10-20 rad/s²
    /// on a 0.01 kg·m² leader: the follower was told to keep pushing into the
    /// wall while the leader left it. It also keeps the follower's own `τ̂_e`
    /// out of its reference (the `k_f J_n/J_d − 1` coefficient on `ψ̂`).
    #[default]
    LeaderRate,
    /// `ẍ_d = +J_d⁻¹(τ̂_h − k_f τ̂_e − B_d ẋ_m − K x_m)`, consistent with eq 28's `+ẍ_d`.
    Corrected,
    /// Eq 41 as printed (opposite sign).
    AsPrinted,
    /// No acceleration feed-forward (`ẍ_d = 0`).
    Off,
}

/// Time constant of the filter on the leader's velocity rate (s): 20 ms,
/// which keeps one 16-bit encoder count of the leader (through the
/// observer's `k1/ε0 = 180 /s`) below 1 rad/s² in the reference.
pub const LEADER_RATE_TIME_CONSTANT: f64 = 0.02;

impl ImpedanceFeedforward {
    /// Factor applied to the target acceleration (0 for the leader rate,
    /// which does not use it).
    pub fn factor(self) -> f64 {
        match self {
            Self::Corrected => 1.0,
            Self::AsPrinted => -1.0,
            Self::Off | Self::LeaderRate => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;

    fn z(inertia: f64) -> TargetImpedance<1> {
        TargetImpedance {
            inertia: Vector1::new(inertia),
            damping: Vector1::new(1.0),
            stiffness: Vector1::new(0.5),
            force_gain: Vector1::new(0.02),
        }
    }

    /// Issue 6's link 2: J_n,max ≈ 77 kg·m² at ρ = 0.3 bounds J_d at 0.46
    /// kg·m²; the old 0.06 is refused, 0.8 accepted, ρ = 0 accepts anything.
    #[test]
    fn target_inertia_below_the_reflected_inertia_error_is_refused() {
        let j = Vector1::new(77.0);
        let e = z(0.06).check_reflected_inertia(&j, 0.3).unwrap_err();
        match e {
            ControlError::ReflectedInertia {
                joint: 0, bound, ..
            } => {
                assert!((bound - 0.462).abs() < 1e-9)
            }
            other => panic!("{other:?}"),
        }
        assert!(e.to_string().contains("negative"));
        assert!(z(0.8).check_reflected_inertia(&j, 0.3).is_ok());
        assert!(z(0.06).check_reflected_inertia(&j, 0.0).is_ok());
    }

    /// With the follower tracking perfectly, the reflected inertia error
    /// feeds the leader's acceleration back on itself with gain
    /// `k_f (J_n − J) / J_d` (here evaluated one step late, as the sampled
    /// loop does): below the bound the gain exceeds 1 and the leader
    /// diverges, above it the leader settles.
    #[test]
    fn the_bound_separates_a_settling_from_a_diverging_leader() {
        let (jn, rho, kf, b, k) = (77.0, 0.3, 0.02, 2.0, 40.0);
        let bound = kf * rho * jn;
        let run = |jd: f64| {
            // (J_d + k_f (J − J_n)) θ̈ + B θ̇ + K θ = 0 with J = (1 − ρ) J_n,
            // written as J_d θ̈ = −B θ̇ − K θ − k_f (J − J_n) θ̈_prev.
            let (mut th, mut thd, mut thdd) = (0.01f64, 0.0f64, 0.0f64);
            let dt = 1e-4;
            for _ in 0..50_000 {
                let acc = (-b * thd - k * th - kf * (-rho * jn) * thdd) / jd;
                thdd = acc;
                thd += acc * dt;
                th += thd * dt;
                if !th.is_finite() || th.abs() > 1.0 {
                    return false;
                }
            }
            th.abs() < 1e-3
        };
        assert!(!run(0.5 * bound));
        assert!(run(1.5 * bound));
    }
    /// A leader of target inertia `J_d` on a reflected wall `k_f K_c`
    /// seen `T_d` late: above the bound of `contact_damping_bound` it
    /// settles, below it it rings up.
    #[test]
    fn contact_damping_bound_separates_a_settling_from_a_ringing_leader() {
        let (jd, kf, kc, delay) = (0.8, 0.02, 3.4e5, 0.005);
        let z = |b: f64| TargetImpedance::<1> {
            inertia: Vector1::new(jd),
            damping: Vector1::new(b),
            stiffness: Vector1::new(0.0),
            force_gain: Vector1::new(kf),
        };
        let bound = z(0.0).contact_damping_bound(&Vector1::new(kc), delay)[0];
        assert!((bound - 34.0).abs() < 1e-9);
        let run = |b: f64| {
            let dt = 1e-5;
            let lag = (delay / dt).round() as usize;
            let mut history = vec![0.01f64; lag + 1];
            let (mut th, mut thd) = (0.01f64, 0.0f64);
            for k in 0..200_000 {
                let delayed = history[k % (lag + 1)];
                let acc = (-b * thd - kf * kc * delayed) / jd;
                thd += acc * dt;
                th += thd * dt;
                history[k % (lag + 1)] = th;
                if !th.is_finite() || th.abs() > 1.0 {
                    return false;
                }
            }
            th.abs() < 1e-3
        };
        assert!(run(1.5 * bound), "1.5 x bound must settle");
        assert!(!run(0.5 * bound), "0.5 x bound must ring up");
    }
}
