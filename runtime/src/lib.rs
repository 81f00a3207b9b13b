//! What `teleop sim` and the `leader` and `follower` daemons share:
//! configuration, the scenarios, and the assembly of the control stations.

pub mod assemble;
pub mod bridge;
pub mod cartesian;
pub mod clock;
pub mod config;
pub mod daemon;
pub mod gains;
pub mod hardware;
pub mod keyfile;
pub mod link;
pub mod logging;
pub mod node;
pub mod operator;
pub mod realtime;
pub mod record;
pub mod scenario;
pub mod sides;
pub mod stats;
pub mod token;
