//! The joint-limit torque safety of 001 §4.3.1 (Table 4.3): a Cartesian
//! controller's joint torques `τ_pi = Jᵀ F_s` know nothing of the joint
//! limits, so each joint that has reached its maximum (minimum) and whose
//! torque would turn it further out gets the holding torque
//! `τ_pd = K_p (q_max − q) − K_d q̇` (`q_min` likewise) instead.
//!
//! One departure, so that the guarantee the table aims at holds: at a limit,
//! `τ_pd`'s damping term points outwards whenever the joint is already moving
//! back inside (`q̇` inwards), which would push the joint towards, and past,
//! the limit it is leaving. The holding torque is therefore saturated at
//! zero on the outward side: at or past `q_max` the commanded torque is never
//! positive, at or below `q_min` never negative. Inside the limits `τ_pi`
//! passes unchanged.

use crate::error::{check_range, ControlError};
use crate::JointVector;
use nalgebra::SMatrix;

/// What the safety did to one joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Guard {
    /// `τ_pi` passed.
    Free,
    /// At or past `q_max` with an outward `τ_pi`: the holding torque was used.
    HeldAtMax,
    /// At or below `q_min` with an outward `τ_pi`: the holding torque was used.
    HeldAtMin,
}

/// Limits and holding gains per joint (Table 4.3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitSafety<const N: usize> {
    min: JointVector<N>,
    max: JointVector<N>,
    kp: JointVector<N>,
    kd: JointVector<N>,
}

impl<const N: usize> LimitSafety<N> {
    /// Limits `min < max` (rad) and holding gains `kp` (N·m/rad), `kd`
    /// (N·m·s/rad), both finite and non-negative.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] naming the joint and the parameter.
    pub fn new(
        min: JointVector<N>,
        max: JointVector<N>,
        kp: JointVector<N>,
        kd: JointVector<N>,
    ) -> Result<Self, ControlError> {
        for j in 0..N {
            check_range(j, "q_min", min[j], f64::MIN, f64::MAX)?;
            check_range(j, "q_max", max[j], min[j].next_up(), f64::MAX)?;
            check_range(j, "kp", kp[j], 0.0, f64::MAX)?;
            check_range(j, "kd", kd[j], 0.0, f64::MAX)?;
        }
        Ok(Self { min, max, kp, kd })
    }

    /// Table 4.3 for the joint torques `tau_pi` at the joint angles `q` (rad)
    /// and rates `qdot` (rad/s): the torques to command and what happened at
    /// each joint. Non-finite inputs pass through as non-finite outputs, for
    /// the station's finite check to catch.
    pub fn apply(
        &self,
        tau_pi: &JointVector<N>,
        q: &JointVector<N>,
        qdot: &JointVector<N>,
    ) -> (JointVector<N>, [Guard; N]) {
        let mut tau = *tau_pi;
        let mut guard = [Guard::Free; N];
        for j in 0..N {
            if q[j] >= self.max[j] && tau_pi[j] > 0.0 {
                let hold = self.kp[j] * (self.max[j] - q[j]) - self.kd[j] * qdot[j];
                tau[j] = hold.min(0.0);
                guard[j] = Guard::HeldAtMax;
            } else if q[j] <= self.min[j] && tau_pi[j] < 0.0 {
                let hold = self.kp[j] * (self.min[j] - q[j]) - self.kd[j] * qdot[j];
                tau[j] = hold.max(0.0);
                guard[j] = Guard::HeldAtMin;
            }
        }
        (tau, guard)
    }

    /// The whole block of Figure 4.5: `τ_pi = Jᵀ F_s` for the Cartesian
    /// force `force` (`[f; m]`, the unit of `J`'s rows), then [`Self::apply`].
    pub fn cartesian(
        &self,
        jacobian: &SMatrix<f64, 6, N>,
        force: &nalgebra::SVector<f64, 6>,
        q: &JointVector<N>,
        qdot: &JointVector<N>,
    ) -> (JointVector<N>, [Guard; N]) {
        self.apply(&(jacobian.transpose() * force), q, qdot)
    }
}

/// The CRS A465's limits ([`super::crs_a465::limits`]) with Table 4.1's PD
/// gains as the holding gains (001 uses a PD "to stay at its current
/// location"; Table 4.1 is its joint PD).
pub fn crs_a465() -> LimitSafety<6> {
    let (min, max) = super::crs_a465::limits();
    let kp = JointVector::<6>::from([143.24, 143.24, 143.24, 28.65, 28.65, 17.19]);
    let kd = JointVector::<6>::from([2.292, 2.292, 2.292, 0.2865, 0.2865, 0.1146]);
    LimitSafety { min, max, kp, kd }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn inside_the_limits_the_torque_passes() {
        let s = crs_a465();
        let tau = JointVector::<6>::from([1.0, -2.0, 3.0, -4.0, 5.0, -6.0]);
        let (out, guard) = s.apply(&tau, &JointVector::zeros(), &JointVector::repeat(1.0));
        assert_eq!(out, tau);
        assert_eq!(guard, [Guard::Free; 6]);
    }

    #[test]
    fn at_the_maximum_an_outward_torque_becomes_the_holding_torque() {
        let s = crs_a465();
        let (_, max) = crate::kinematics::crs_a465::limits();
        let mut q = JointVector::<6>::zeros();
        q[1] = max[1] + 0.01;
        let mut qdot = JointVector::<6>::zeros();
        qdot[1] = 0.5; // still moving out
        let mut tau = JointVector::<6>::zeros();
        tau[1] = 10.0;
        let (out, guard) = s.apply(&tau, &q, &qdot);
        assert_eq!(guard[1], Guard::HeldAtMax);
        let expected = 143.24 * (-0.01) - 2.292 * 0.5;
        assert!((out[1] - expected).abs() < 1e-12, "{}", out[1]);
        // An inward torque at the limit passes.
        tau[1] = -10.0;
        assert_eq!(s.apply(&tau, &q, &qdot).0[1], -10.0);
    }

    #[test]
    fn the_holding_torque_never_points_out_while_the_joint_returns() {
        // Exactly at q_min, moving back inside fast: Table 4.3's τ_pd would be
        // −K_d q̇ < 0, outward; it is saturated at zero.
        let s = crs_a465();
        let (min, _) = crate::kinematics::crs_a465::limits();
        let q = min;
        let qdot = JointVector::<6>::repeat(2.0);
        let (out, guard) = s.apply(&JointVector::repeat(-1.0), &q, &qdot);
        assert_eq!(guard, [Guard::HeldAtMin; 6]);
        assert_eq!(out, JointVector::<6>::zeros());
    }

    #[test]
    fn bad_limits_are_refused_by_name() {
        let z = JointVector::<2>::zeros();
        let e = LimitSafety::new(z, z, z, z).unwrap_err();
        assert!(
            matches!(
                e,
                ControlError::OutOfRange {
                    joint: 0,
                    name: "q_max",
                    ..
                }
            ),
            "{e}"
        );
        let ok = LimitSafety::new(-JointVector::repeat(1.0), JointVector::repeat(1.0), z, z);
        assert!(ok.is_ok());
    }

    proptest! {
        /// The commanded torque never pushes a joint at or past a limit
        /// further past it; inside the limits it is `τ_pi` itself.
        #[test]
        fn never_pushes_past_a_limit(
            q in proptest::array::uniform6(-4.0f64..4.0),
            qdot in proptest::array::uniform6(-10.0f64..10.0),
            force in proptest::array::uniform6(-100.0f64..100.0),
            j in proptest::array::uniform6(proptest::array::uniform6(-1.0f64..1.0)),
        ) {
            let s = crs_a465();
            let (min, max) = crate::kinematics::crs_a465::limits();
            let (q, qdot) = (JointVector::<6>::from(q), JointVector::<6>::from(qdot));
            let jac = SMatrix::<f64, 6, 6>::from_fn(|r, c| j[r][c]);
            let force = nalgebra::SVector::<f64, 6>::from(force);
            let tau_pi = jac.transpose() * force;
            let (tau, _) = s.cartesian(&jac, &force, &q, &qdot);
            for i in 0..6 {
                if q[i] >= max[i] {
                    prop_assert!(tau[i] <= 0.0, "joint {i} at max pushed out: {}", tau[i]);
                } else if q[i] <= min[i] {
                    prop_assert!(tau[i] >= 0.0, "joint {i} at min pushed out: {}", tau[i]);
                } else {
                    prop_assert_eq!(tau[i], tau_pi[i]);
                }
            }
        }
    }
}
