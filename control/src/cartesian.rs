//! Cartesian teleoperation of 001's 6-DOF system in pure code: the
//! twin-pantograph master and the CRS A465 slave, shaped as a leader law and
//! a follower law with a packet between them, so that it can become a
//! scheme of the station interface.
//!
//! * [`slave`]: per-joint TSMCSPO on the A465 with the SPO's `τ̂_e` mapped to
//!   a tool wrench through the damped `J^{−T}` (both seeds joined);
//! * [`packet`]: what travels: the master's pose, twist and clutch button
//!   down; the estimated wrench up;
//! * [`leader`]: the master side (forward kinematics with the tip check,
//!   filtered derivative, the 200 Hz Jacobian, the reflected wrench as
//!   `τ = Jᵀ F`);
//! * [`identify`]: the joints' friction fitted from a slow sweep;
//! * [`scheme`]: the schemes of 001 in Cartesian form (KFB, PEB, wave
//!   variables) beside the TSMCSPO, one selector for both sides;
//! * [`follower`]: the slave side (clutch and motion scale, the 8-solution
//!   inverse kinematics with least-motion selection, TSMCSPO, the joint-limit
//!   torque safety of Table 4.3, the wrench estimate sent back).

pub mod contact;
pub mod follower;
pub mod identify;
pub mod leader;
pub mod packet;
pub mod scheme;
pub mod slave;

/// A 6-vector `[v; ω]` or `[f; m]` (base frame).
pub type Twist = nalgebra::SVector<f64, 6>;
