//! The `teleop` command's library: configuration, scenarios, the lockstep
//! simulator that drives the leader and follower stations of `teleop-control`
//! against the plants of `teleop-sim`, and its reports.

pub mod bench;
pub mod calibrate;
pub mod cartesian_sim;
pub mod compare;
pub mod demo;
pub mod demo_six;
pub mod identify;
pub mod kinematics;
pub mod mock_driver;
pub mod netem;
pub mod params;
pub mod plot;
pub mod recording;
pub mod replay;
pub mod report;
pub mod scheme_compare;
pub mod series;
pub mod sim;
pub mod simrecord;
pub mod sweep;

pub use teleop_runtime::{config, scenario};
