//! What `teleop sim` and the `leader` and `follower` daemons share:
//! configuration, the scenarios, and the assembly of the control stations.

pub mod assemble;
pub mod config;
pub mod scenario;
