//! 001's 6-DOF system through the toolkit: the twin-pantograph master with
//! the operator's hand, the CRS A465 slave with its environment, and the
//! stations around the Cartesian laws of `teleop_control::cartesian`.
//!
//! * [`station`]: one tick function per side behind hardware traits, with
//!   the safety stage (readings and the partner's packet checked before
//!   use, every command checked, any failure: zero torque and a latched
//!   [`teleop_control::station::Fault`]);
//! * [`plant`]: the simulated hardware those traits drive;
//! * [`scenario`]: the operator's scripts (free motion, compliant box lid,
//!   writing on a stiff surface; each without and with 50 ms delay);
//! * [`setup`]: building all of it from a configuration, for `teleop sim`
//!   and the daemons alike.

pub mod plant;
pub mod scenario;
pub mod setup;
pub mod station;
