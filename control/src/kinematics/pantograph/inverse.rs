//! Inverse kinematics of the twin pantograph: from an end-effector pose to
//! the seven joints, in the assembly mode [`super::forward`] takes (elbows
//! out, tip forward, `cos q6 > 0`). Used by the tests (FK ∘ IK, finite
//! differences of IK against `J⁻¹`) and by simulators that place the master.

use super::{angle, five_bar, wrap, Joints, PantographError, PantographParams, Side, SINGULAR};
use nalgebra::{Isometry3, Rotation3, UnitQuaternion, Vector2, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

/// Inverse kinematics of one five-bar: the joints `(q1, q2, q3)` that put its
/// tip at `target` (base frame), elbows out, tip forward of the base line.
///
/// # Errors
/// [`PantographError::OutOfReach`] when either side cannot reach the tip.
pub fn five_bar_inverse(
    params: &PantographParams,
    side: Side,
    target: &Vector3<f64>,
) -> Result<(f64, f64, f64), PantographError> {
    let p = params;
    let h = match side {
        Side::Top => p.height_top,
        Side::Bottom => p.height_bottom,
    };
    let rel = target - Vector3::new(0.0, p.l1, h);
    let rho = rel.x.hypot(rel.z);
    if rho < SINGULAR * (p.l2 + p.l3) {
        return Err(PantographError::OutOfReach { side });
    }
    let q1 = (-rel.z).atan2(rel.x);
    let s = rel.y;
    let two_link = |base_y: f64, a: f64, b: f64| {
        let v = Vector2::new(rho, s - base_y);
        let d = v.norm();
        let c = (a * a + d * d - b * b) / (2.0 * a * d);
        (c.abs() <= 1.0).then(|| (angle(&v), c.acos()))
    };
    let (a3, b3) = two_link(0.0, p.l2, p.l3).ok_or(PantographError::OutOfReach { side })?;
    let (a2, b2) = two_link(-2.0 * p.l1, p.l5, p.l4).ok_or(PantographError::OutOfReach { side })?;
    Ok((q1, wrap(a2 - b2), wrap(a3 + b3)))
}

/// Inverse kinematics of the twin pantograph: the seven joints for the
/// end-effector pose `pose` (tips at `O8 ∓ l8 j8`, eq 3.14; roll from the
/// wrist decomposition with `cos q6 > 0`, the branch [`super::forward`] takes).
///
/// # Errors
/// [`PantographError::NotFinite`], [`PantographError::OutOfReach`], or the
/// errors of [`super::forward`] at the solution (e.g. the gimbal lock).
pub fn inverse(
    params: &PantographParams,
    pose: &Isometry3<f64>,
) -> Result<Joints, PantographError> {
    let t = pose.translation.vector;
    let r = pose.rotation;
    if let Some(index) = t.iter().chain(r.coords.iter()).position(|v| !v.is_finite()) {
        return Err(PantographError::NotFinite { index });
    }
    let j8 = r * Vector3::y();
    let (q1, q2, q3) = five_bar_inverse(params, Side::Top, &(t - params.l8 * j8))?;
    let (q1b, q2b, q3b) = five_bar_inverse(params, Side::Bottom, &(t + params.l8 * j8))?;
    let top = five_bar(params, Side::Top, q1, q2, q3)?;
    // M = R_z(θ4) R_x(q5) R_y(q6) = ⁵R⁻¹ ⁸R R_x(π/2); the first row of
    // R_z(θ4)ᵀ M is (c6, 0, s6), which fixes θ4 up to π; take c6 > 0.
    let m: Rotation3<f64> = (top.tip_frame.rotation.inverse()
        * r
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2))
    .to_rotation_matrix();
    let m = m.matrix();
    let mut theta4 = (-m[(0, 1)]).atan2(m[(1, 1)]);
    if theta4.cos() * m[(0, 0)] + theta4.sin() * m[(1, 0)] < 0.0 {
        theta4 += PI;
    }
    let q4 = wrap(theta4 - params.roll_zero);
    Ok(Joints::from([q1, q2, q3, q1b, q2b, q3b, q4]))
}
