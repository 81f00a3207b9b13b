//! Pure control laws of the teleop system.
//!
//! Everything here is a plain struct stepped with explicit inputs and an explicit
//! period: no clock reads, no I/O, no allocation in any `step`. The same code is
//! driven by the lockstep simulator (`teleop sim`) and by the real-time control
//! threads of the daemons.
//!
//! Reference documents: `000` is Kallu et al., Remote Sens. 13:1648 (2021);
//! `ERRATA.md` lists where its equations are not taken literally. Each law cites
//! the equation it implements.

pub mod align;
pub mod arm;
pub mod cartesian;
pub mod clutch;
pub mod error;
pub mod follower;
pub mod hydraulic;
pub mod impedance;
pub mod kinematics;
pub mod law;
pub mod leader;
pub mod math;
pub mod normalise;
pub mod presets;
pub mod reaction;
pub mod scheme;
pub mod spo;
pub mod station;
pub mod supervision;
pub mod tsmc;
pub mod units;

pub use error::ControlError;

/// Fixed-size column vector of `N` joint values (SI units).
pub type JointVector<const N: usize> = nalgebra::SVector<f64, N>;
