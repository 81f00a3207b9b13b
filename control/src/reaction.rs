//! Torques from perturbation estimates (eqs 45-48 of 000, ERRATA 10).
//!
//! The actuator mapping of this crate is the inverse of the nominal joint
//! model (ERRATA 7): the follower commands `T = J_n α3 ū + D_n x̂2 + G_n(θ)`.
//! The true joint obeys `(M θ̈)_j + c_j + G_j + D θ̇ + F_c + τ_e = T` (eqs 1-4).
//! Writing `θ̈ = α3 ū + ψ` (eq 14) and subtracting,
//!
//! `J_n ψ = −τ_e − [(M − J_n) θ̈]_j − c_j − (G − G_n)_j − (D θ̇ − D_n x̂2) − F_c − (T − T_applied)`.
//!
//! With the model errors taken as zero ("the uncertainties could be considered
//! as null", 000 after eq 48) this gives `τ̂_e = −J_n ψ̂`. Eq 47 prints
//! `+J ψ̂` because 000 defines ψ with the opposite sign and leaves gravity in ψ;
//! here gravity is compensated in the mapping, so it does not appear. The sign
//! is verified against the simulator's true contact torque (`teleop sim
//! --scenario ee-contact`, and the workspace test `contact_estimate`).
//!
//! On the leader (eq 36, `J_m θ̈ + B_m θ̇ = u_m + τ_h`) the same construction
//! gives `ψ = τ_h/J_m + model errors`, so `τ̂_h = J_m ψ̂`.

use crate::JointVector;

/// Estimated reaction torque of the follower (N·m): `τ̂_e = −J_n ψ̂` (eq 47, sign per
/// this crate's ψ convention; see the module docs).
pub fn reaction_torque<const N: usize>(
    nominal_inertia: &JointVector<N>,
    perturbation: &JointVector<N>,
) -> JointVector<N> {
    -nominal_inertia.component_mul(perturbation)
}

/// Estimated operator torque on the leader (N·m): `τ̂_h = J_m ψ̂`.
pub fn operator_torque<const N: usize>(
    nominal_inertia: &JointVector<N>,
    perturbation: &JointVector<N>,
) -> JointVector<N> {
    nominal_inertia.component_mul(perturbation)
}
