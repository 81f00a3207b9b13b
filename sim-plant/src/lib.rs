//! Simulated plant for teleop: the 3-DOF hydraulic follower arm of 000, the
//! leader device with the operator's hand on it, and the environment.
//!
//! Everything is integrated with fixed-step RK4, sub-stepped within the control
//! period, and is deterministic for a given seed. The true contact torque is
//! exposed for evaluation only; the controllers never see it.

pub mod encoder;
pub mod environment;
pub mod hydraulic_arm;
pub mod integrate;
pub mod leader_device;
pub mod operator;

pub use environment::Wall;
pub use hydraulic_arm::{HydraulicArm, HydraulicArmParams};
pub use leader_device::{LeaderDevice, LeaderDeviceParams};
pub use operator::{Operator, Trajectory};

/// Smooth Coulomb friction `F_c tanh(v / v_s)` with `v_s` = [`STICTION_VELOCITY`].
///
/// A tanh keeps the dynamics Lipschitz for the explicit integrator; it
/// under-models true stiction (a stopped joint carries no friction torque).
#[inline]
pub fn coulomb(fc: f64, v: f64) -> f64 {
    fc * (v / STICTION_VELOCITY).tanh()
}

/// Velocity scale of the smooth Coulomb model (m/s or rad/s).
pub const STICTION_VELOCITY: f64 = 1e-3;
