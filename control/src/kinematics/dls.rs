//! Damped least squares near singular configurations (Nakamura & Hanafusa
//! 1986; Chiaverini's adaptive damping): the joint rate for a Cartesian
//! velocity `q̇ = Jᵀ(J Jᵀ + λ² I)⁻¹ v`, and the Cartesian wrench for a joint
//! torque `F = (J Jᵀ + λ² I)⁻¹ J τ` (a damped `J^{−T}`). The damping is zero
//! while the smallest singular value `σ_min` of `J` is at least `ε`, and grows
//! to `λ_max` as `σ_min` falls to zero: `λ² = (1 − (σ_min/ε)²) λ_max²`. Away
//! from singularities the result is exact; at one it is bounded
//! (`‖q̇‖ ≤ ‖v‖ / (2 λ_max)`) instead of infinite. The rule for this project:
//! every use of `J⁻¹` or `J^{−T}` on the CRS A465 goes through here.

use nalgebra::{SMatrix, SVector};

/// The damping rule (units of `J`'s singular values: m/rad for the
/// translational rows).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Damping {
    /// Singular value below which damping starts, `ε`.
    pub threshold: f64,
    /// Damping at an exact singularity, `λ_max`.
    pub max: f64,
}

impl Damping {
    /// `λ²` for a Jacobian whose smallest singular value is `sigma_min`.
    pub fn lambda_squared(&self, sigma_min: f64) -> f64 {
        if sigma_min >= self.threshold {
            0.0
        } else {
            let r = sigma_min / self.threshold;
            (1.0 - r * r) * self.max * self.max
        }
    }
}

/// `J Jᵀ + λ² I` with the adaptive `λ` for a 6×6 Jacobian.
fn damped_gram(j: &SMatrix<f64, 6, 6>, damping: &Damping) -> SMatrix<f64, 6, 6> {
    let sigma_min = j.singular_values().min();
    j * j.transpose() + SMatrix::<f64, 6, 6>::identity() * damping.lambda_squared(sigma_min)
}

/// Joint rates for the Cartesian velocity `v` (`[v; ω]`); NaN only if `J`
/// itself is not finite.
pub fn joint_rates(
    j: &SMatrix<f64, 6, 6>,
    v: &SVector<f64, 6>,
    damping: &Damping,
) -> SVector<f64, 6> {
    let g = damped_gram(j, damping);
    match g.cholesky() {
        Some(c) => j.transpose() * c.solve(v),
        None => SVector::repeat(f64::NAN),
    }
}

/// The Cartesian wrench `[F; M]` that the joint torques `τ` balance, a damped
/// `J^{−T} τ` (the SPO's `τ̂_e` as a tool force, issue 10).
pub fn wrench(j: &SMatrix<f64, 6, 6>, tau: &SVector<f64, 6>, damping: &Damping) -> SVector<f64, 6> {
    let g = damped_gram(j, damping);
    match g.cholesky() {
        Some(c) => c.solve(&(j * tau)),
        None => SVector::repeat(f64::NAN),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::crs_a465::{chain, Joints};

    const D: Damping = Damping {
        threshold: 0.02,
        max: 0.05,
    };

    #[test]
    fn away_from_singularities_it_is_the_exact_inverse() {
        let q = Joints::from([0.1, 0.3, 0.5, 0.2, 0.8, -0.4]);
        let j = chain().jacobian(&q);
        let v = SVector::<f64, 6>::from([0.1, -0.05, 0.02, 0.3, 0.0, -0.1]);
        let qdot = joint_rates(&j, &v, &D);
        assert!((j * qdot - v).norm() < 1e-9);
        let tau = SVector::<f64, 6>::from([1.0, 2.0, -1.0, 0.1, 0.2, 0.0]);
        let f = wrench(&j, &tau, &D);
        assert!((j.transpose() * f - tau).norm() < 1e-9);
    }

    #[test]
    fn at_the_wrist_singularity_rates_stay_bounded() {
        // θ5 → 0: J loses rank; the joint rate for a fixed Cartesian
        // velocity stays below ‖v‖/(2 λ_max) all the way.
        let v = SVector::<f64, 6>::from([0.0, 0.0, 0.0, 0.0, 0.3, 0.3]);
        for t5 in [0.1, 1e-2, 1e-4, 1e-8, 0.0] {
            let q = Joints::from([0.1, 0.3, 0.5, 0.2, t5, -0.4]);
            let qdot = joint_rates(&chain().jacobian(&q), &v, &D);
            assert!(qdot.iter().all(|x| x.is_finite()), "θ5 = {t5}");
            assert!(
                qdot.norm() <= v.norm() / (2.0 * D.max) + 1e-9,
                "θ5 = {t5}: {}",
                qdot.norm()
            );
        }
    }

    #[test]
    fn at_the_waist_and_the_boundary_it_stays_finite() {
        // Stretched arm (ψ = 0, workspace boundary) and wrist centre on the waist axis.
        let stretched = Joints::from([0.0, 0.2, -std::f64::consts::FRAC_PI_2, 0.0, 0.5, 0.0]);
        // φ2 = 0 and a2 + d4 cos ψ = 0 put the wrist centre on the waist axis.
        let psi = (-0.3048f64 / 0.3302).acos();
        let on_axis = Joints::from([
            0.0,
            std::f64::consts::FRAC_PI_2,
            psi - std::f64::consts::FRAC_PI_2,
            0.0,
            0.5,
            0.0,
        ]);
        let wc = chain().frames(&on_axis)[3].translation.vector;
        assert!(wc.x.hypot(wc.y) < 1e-12, "{wc}");
        let tau = SVector::<f64, 6>::repeat(1.0);
        for q in [stretched, on_axis] {
            let j = chain().jacobian(&q);
            let f = wrench(&j, &tau, &D);
            assert!(f.iter().all(|x| x.is_finite()) && f.norm() < 1e4, "{f}");
        }
    }
}
