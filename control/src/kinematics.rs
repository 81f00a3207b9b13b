//! Kinematics of 001's robots, pure and on fixed-size types.
//!
//! * [`dh`]: serial chains in standard DH form, forward kinematics and the
//!   geometric Jacobian (001 §2.2-2.3, eqs 2.1-2.5);
//! * [`crs_a465`]: the CRS A465 slave (Table 2.1) with its eight
//!   inverse-kinematics solutions (§2.4) and the least-motion selection (§4.2.1);
//! * [`dls`]: damped least squares for `J⁻¹` and `J^{−T}` near singularities;
//! * [`rnea`]: rigid-body dynamics of a chain (recursive Newton-Euler);
//! * [`pantograph`]: the twin-pantograph master (chapter 3), its tip check,
//!   pose and Jacobian with `τ = Jᵀ F`;
//! * [`limit_safety`]: the joint-limit torque safety of Table 4.3;
//! * [`multirate`]: the slow-loop Jacobian held for the fast loop (§4.1.1).

pub mod crs_a465;
pub mod dh;
pub mod dls;
pub mod limit_safety;
pub mod multirate;
pub mod pantograph;
pub mod rnea;
