//! The Jacobian of the twin pantograph (001 §3.3) and `τ = Jᵀ F` through the
//! Moore-Penrose pseudo-inverse (eqs 3.39-3.41).
//!
//! The thesis builds the inverse Jacobian `H = J⁻¹` (7×6, `q̇ = H ẋ`, eq
//! 3.39) as a chain; this module keeps its structure and replaces the steps
//! whose text is garbled by their derivation:
//!
//! 1. `T1` (eqs 3.13-3.14): the end-effector twist `[v; ω]` at `O8` gives the
//!    tip velocities `Ȯ5 = v + l8 j8 × ω` (top) and `Ȯ5b = v − l8 j8 × ω`.
//! 2. `T3`, `T7` (eqs 3.15-3.36): each tip velocity gives that pantograph's
//!    three joint rates. Instead of eqs 3.19-3.35 (`V1`, `V2`, derived for
//!    `θ1 = 0` and partly illegible), the closure is differentiated directly
//!    (implicit-function theorem): the tilt moves the tip along the plane
//!    normal, `∂P/∂q1 = −ρ z_p` (`ρ` the tip's distance from the tilt axis),
//!    so `q̇1 = −z_p·Ṗ/ρ`; the in-plane constraints `‖P − O2‖ = l3`,
//!    `‖P − O4‖ = l4` give `q̇3 = (P − O2)·Ṗ / ((P − O2)·∂O2/∂q3)` and
//!    `q̇2 = (P − O4)·Ṗ / ((P − O4)·∂O4/∂q2)`, whose denominators are
//!    `l2 l3 sin θ3` and `l5 l4 sin θ3'` (zero when a proximal and its distal
//!    link align: the stretched or folded linkage, reported as
//!    [`Singularity::LinksAligned`]).
//! 3. `T4`, `T5`, `T8` (eqs 3.17, 3.37-3.38): the wrist's relative angular
//!    velocity `⁵ω8 = ω − ω5`, `ω5 = k1 q̇1 + z_p φ̇3` (`φ3 = θ2 + θ3`, the
//!    direction of link 3), is resolved on the wrist axes `[k5 k6 k7]`; the
//!    roll rate is its first component (eq 3.38).
//!
//! `H` has full column rank away from the singularities: then
//! `J = H⁺ = (Hᵀ H)⁻¹ Hᵀ` (eq 3.41) is its exact left inverse, `J ẋ`-consistent
//! joint motions map back to the twist, and `τ = Jᵀ F = H (Hᵀ H)⁻¹ F` is the
//! least-norm torque that balances `F`: it satisfies `Hᵀ τ = F` exactly, i.e.
//! `τᵀ q̇ = Fᵀ ẋ` for every motion the linkage can make (virtual work), and has
//! no component along the one internal-force direction (the handle's
//! tension, which does no work). The pseudo-inverse is taken through the SVD
//! rather than the normal equations of eq 3.41 (the same matrix, without
//! squaring `H`'s condition number near the stretched linkage).
//!
//! The twist is `[v; ω]`: `v` the velocity of `O8` and `ω` the angular
//! velocity, both in the base frame; the wrench `F = [f; m]` is the force at
//! `O8` and the moment, in the same frame and in the unit of the parameters.

use super::{
    forward, Joints, PantographError, PantographParams, Side, Singularity, TwinState, SINGULAR,
};
use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};

/// A 6-vector `[v; ω]` or `[f; m]`.
pub type Twist = SVector<f64, 6>;

fn cross2(a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// The three joint rates `(q̇1, q̇2, q̇3)` of one pantograph and the angular
/// velocity of its link 3 (base frame) for the tip velocity `pdot` (base
/// frame): step 2 of the module documentation.
fn side_rates(
    params: &PantographParams,
    state: &TwinState,
    side: Side,
    pdot: &Vector3<f64>,
) -> Result<([f64; 3], Vector3<f64>), PantographError> {
    let fb = match side {
        Side::Top => &state.top,
        Side::Bottom => &state.bottom,
    };
    let p = params;
    let singular = |kind| PantographError::Singular { side, kind };
    let local = fb.plane.rotation.inverse() * pdot;
    let rho = fb.tip.x;
    if rho.abs() < SINGULAR * (p.l2 + p.l3) {
        return Err(singular(Singularity::TipOnTiltAxis));
    }
    let q1dot = -local.z / rho;
    let pd = Vector2::new(local.x, local.y);
    let a = fb.tip - fb.o2;
    let b = fb.tip - fb.o4;
    if cross2(&a, &b).abs() < SINGULAR * p.l3 * p.l4 {
        return Err(singular(Singularity::DistalAligned));
    }
    // ∂O2/∂q3 and ∂O4/∂q2: the proximal links turned by π/2.
    let e3 = Vector2::new(-fb.o2.y, fb.o2.x);
    let e2 = Vector2::new(-(fb.o4.y + 2.0 * p.l1), fb.o4.x);
    let (den3, den2) = (a.dot(&e3), b.dot(&e2));
    if den3.abs() < SINGULAR * p.l2 * p.l3 || den2.abs() < SINGULAR * p.l5 * p.l4 {
        return Err(singular(Singularity::LinksAligned));
    }
    let q3dot = a.dot(&pd) / den3;
    let q2dot = b.dot(&pd) / den2;
    let phi3dot = cross2(&a, &(pd - e3 * q3dot)) / (p.l3 * p.l3);
    let k1 = fb.plane.rotation * Vector3::y();
    let normal = fb.plane.rotation * Vector3::z();
    Ok(([q1dot, q2dot, q3dot], k1 * q1dot + normal * phi3dot))
}

/// `q̇ = J⁻¹ ẋ` (eq 3.39): the seven joint rates for the end-effector twist
/// `twist` at the state `state`.
///
/// # Errors
/// [`PantographError::Singular`] at a stretched, folded or distal-aligned
/// five-bar, with the tip on a tilt axis, or at the wrist's gimbal lock.
pub fn joint_rates(
    params: &PantographParams,
    state: &TwinState,
    twist: &Twist,
) -> Result<Joints, PantographError> {
    let v = twist.fixed_rows::<3>(0).into_owned();
    let w = twist.fixed_rows::<3>(3).into_owned();
    // T1, eq 3.14.
    let lever = params.l8 * state.j8.cross(&w);
    let (top, w5) = side_rates(params, state, Side::Top, &(v + lever))?;
    let (bottom, _) = side_rates(params, state, Side::Bottom, &(v - lever))?;
    // T4, T8: eqs 3.17, 3.37-3.38.
    let [k5, k6, k7] = state.wrist_axes();
    let axes = Matrix3::from_columns(&[k5, k6, k7]);
    let lu = axes.lu();
    if lu.determinant().abs() < 1e-6 {
        return Err(PantographError::Singular {
            side: Side::Top,
            kind: Singularity::Gimbal,
        });
    }
    let wrist = lu.solve(&(w - w5)).ok_or(PantographError::Singular {
        side: Side::Top,
        kind: Singularity::Gimbal,
    })?;
    Ok(Joints::from([
        top[0], top[1], top[2], bottom[0], bottom[1], bottom[2], wrist[0],
    ]))
}

/// The inverse Jacobian `H = J⁻¹` (7×6) of eq 3.39, column `i` the joint rates
/// for the unit twist `e_i`.
///
/// # Errors
/// As [`joint_rates`].
pub fn inverse_jacobian(
    params: &PantographParams,
    state: &TwinState,
) -> Result<SMatrix<f64, 7, 6>, PantographError> {
    let mut h = SMatrix::<f64, 7, 6>::zeros();
    for i in 0..6 {
        let rates = joint_rates(params, state, &Twist::ith(i, 1.0))?;
        h.set_column(i, &rates);
    }
    Ok(h)
}

/// The master's Jacobians at one configuration: what the slow loop computes
/// and the fast loop uses (§4.1.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PantographJacobian {
    /// `H = J⁻¹` (7×6), eq 3.39.
    pub inverse: SMatrix<f64, 7, 6>,
    /// `J = H⁺` (6×7), eq 3.41: `ẋ = J q̇` for every motion the linkage can make.
    pub jacobian: SMatrix<f64, 6, 7>,
}

impl PantographJacobian {
    /// Both Jacobians at the joints `q`.
    ///
    /// # Errors
    /// The errors of [`forward`] and [`joint_rates`]; a pseudo-inverse that
    /// fails (only for a non-finite `H`) is reported as
    /// [`Singularity::LinksAligned`].
    pub fn at(params: &PantographParams, q: &Joints) -> Result<Self, PantographError> {
        let state = forward(params, q)?;
        Self::at_state(params, &state)
    }

    /// Both Jacobians at an already solved state.
    ///
    /// # Errors
    /// As [`PantographJacobian::at`].
    pub fn at_state(params: &PantographParams, state: &TwinState) -> Result<Self, PantographError> {
        let inverse = inverse_jacobian(params, state)?;
        let svd = inverse.svd(true, true);
        let eps = svd.singular_values.max() * 1e-13;
        let jacobian = svd
            .pseudo_inverse(eps)
            .ok()
            .filter(|j| j.iter().all(|v| v.is_finite()))
            .ok_or(PantographError::Singular {
                side: Side::Top,
                kind: Singularity::LinksAligned,
            })?;
        Ok(Self { inverse, jacobian })
    }

    /// `τ = Jᵀ F` (eq 3.40): the seven motor torques for the wrench `F`
    /// (`[f; m]` at `O8`, base frame).
    pub fn torques(&self, wrench: &Twist) -> Joints {
        self.jacobian.transpose() * wrench
    }

    /// `ẋ = J q̇`: the end-effector twist for measured joint rates (least
    /// squares when the rates disagree with the closure).
    pub fn twist(&self, qdot: &Joints) -> Twist {
        self.jacobian * qdot
    }
}
