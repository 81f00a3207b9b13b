//! Identification of a joint's friction, and of the gravity model's local
//! error, from a slow sweep (issue 6's identification step, for the A465):
//! while the joint is moved back and
//! forth, the residual torque `r = T_applied − τ_n(q, q̇, q̈_d)` (the drives'
//! torque less the nominal rigid-body model) is fitted by least squares to
//!
//! `r = F_c sign(q̇) + B q̇ + a + b (q − q̄)`,
//!
//! the Coulomb and viscous friction plus a local linear gravity error (the
//! sweep is small, so the nominal masses' error is close to linear in `q`
//! over it; `q̄` is the sweep's mean angle), which the nominal model can
//! then correct near the swept pose
//! ([`super::slave::CrsNominal::gravity_correction`]). Samples slower than a threshold
//! are left out: there the smooth friction model and stiction do not
//! separate.

use crate::error::ControlError;
use nalgebra::{Matrix4, Vector4};

/// Friction of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionFit {
    /// Coulomb friction `F_c` (N·m).
    pub coulomb: f64,
    /// Viscous friction `B` (N·m·s/rad).
    pub viscous: f64,
    /// The local gravity error `a` at the sweep's mean angle (N·m).
    pub offset: f64,
    /// Its slope `b` with the joint's angle (N·m/rad).
    pub slope: f64,
    /// The sweep's mean angle `q̄` (rad).
    pub mean: f64,
    /// Samples used.
    pub samples: usize,
}

/// Fit `(q, q̇, r)` samples (rad, rad/s, N·m), using those with
/// `|q̇| ≥ min_speed` (rad/s).
///
/// # Errors
/// [`ControlError::OutOfRange`] (`identify.samples`) when too few samples in
/// both directions make the fit singular.
pub fn fit_friction(
    samples: impl Iterator<Item = (f64, f64, f64)> + Clone,
    min_speed: f64,
) -> Result<FrictionFit, ControlError> {
    let used = samples.filter(|s| s.1.abs() >= min_speed);
    let (mut n, mut mean) = (0usize, 0.0);
    for (q, _, _) in used.clone() {
        n += 1;
        mean += q;
    }
    mean /= n.max(1) as f64;
    let (mut ata, mut atb) = (Matrix4::<f64>::zeros(), Vector4::<f64>::zeros());
    for (q, qd, r) in used {
        let row = Vector4::new(qd.signum(), qd, 1.0, q - mean);
        ata += row * row.transpose();
        atb += row * r;
    }
    let refuse = ControlError::OutOfRange {
        joint: usize::MAX,
        name: "identify.samples (moving both ways)",
        value: n as f64,
        min: 4.0,
        max: f64::INFINITY,
    };
    let x = ata.cholesky().ok_or(refuse)?.solve(&atb);
    Ok(FrictionFit {
        coulomb: x[0],
        viscous: x[1],
        offset: x[2],
        slope: x[3],
        mean,
        samples: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn friction_and_a_gravity_slope_are_separated() {
        let samples: Vec<(f64, f64, f64)> = (0..2000)
            .map(|i| {
                let t = i as f64 * 0.005;
                let (q, qd) = (0.5 + 0.1 * (3.0 * t).sin(), 0.3 * (3.0 * t).cos());
                let r = 1.4 * qd.signum() + 2.5 * qd + 0.7 - 3.0 * (q - 0.5);
                (q, qd, r)
            })
            .collect();
        let f = fit_friction(samples.iter().copied(), 0.05).unwrap();
        assert!(
            (f.coulomb - 1.4).abs() < 1e-9 && (f.viscous - 2.5).abs() < 1e-9,
            "{f:?}"
        );
        assert!(fit_friction(std::iter::empty(), 0.05).is_err());
    }
}
