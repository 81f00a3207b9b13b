//! Simulated plant for teleop: the 3-DOF hydraulic follower arm of 000, the
//! leader device with the operator's hand on it, and the environment.
//!
//! Everything is integrated with fixed-step RK4, sub-stepped within the control
//! period, and is deterministic for a given seed. The true contact torque is
//! exposed for evaluation only; the controllers never see it.

pub mod arm_params;
pub mod cartesian_env;
pub mod crs_a465;
pub mod crs_identify;
pub mod dynamics;
pub mod encoder;
pub mod environment;
pub mod friction;
pub mod ft_sensor;
pub mod hydraulic_arm;
pub mod impairment;
pub mod integrate;
pub mod leader_device;
pub mod network;
pub mod operator;
pub mod pantograph_device;
pub mod sensors;
pub mod valve;

pub use arm_params::{BaseMotorParams, HydraulicArmParams};
pub use environment::{Payload, ToolKinematics, Wall};
pub use hydraulic_arm::HydraulicArm;
pub use leader_device::{LeaderDevice, LeaderDeviceParams};
pub use operator::{Operator, Trajectory};

/// Smooth Coulomb friction `F_c x / sqrt(1 + x²)`, `x = v / v_s`, with
/// `v_s` = [`STICTION_VELOCITY`] (an algebraic sigmoid: the shape of a tanh
/// at a third of its cost).
///
/// Used by the leader device, whose friction is small against its motors; the
/// hydraulic arm has stiction ([`friction`]).
#[inline]
pub fn coulomb(fc: f64, v: f64) -> f64 {
    let x = v / STICTION_VELOCITY;
    fc * x / (1.0 + x * x).sqrt()
}

/// Velocity scale of the smooth Coulomb model (m/s or rad/s).
pub const STICTION_VELOCITY: f64 = 1e-3;
