//! One interface for every scheme: a pair of per-tick laws, one per side,
//! that the stations run ([`crate::station`]), with the packets they
//! exchange. `teleop sim` and the daemons drive the stations; adding a
//! scheme touches this module and the configuration's enum, nothing else.
//!
//! * [`Scheme`], [`SchemeSettings`]: which scheme and its gains;
//! * [`Downlink`], [`Uplink`]: what crosses the link (a superset);
//! * [`LeaderLaw`], [`FollowerLaw`]: `receive(packet)` for each packet that
//!   arrives (CSM and the wave integral need each one), then per tick
//!   `command(…)` and `packet(…)`.
//!
//! Units: torques in the channel are the follower's N·m; the leader renders
//! `k_f` (000's force gain) times them, as eq 38 does with `τ̂_e`. The
//! laws differentiate their encoders with `s/(τ_c s + 1)` (001 §4.3).
//! Under `tsmcspo-impedance` the leader runs eq 38 and the follower
//! TSMCSPO exactly as before this interface existed.

mod channel;
mod follower_law;
mod leader_law;
mod packet;
mod settings;
#[cfg(test)]
mod tests;

pub use channel::CSM_FIFO;
pub use follower_law::{FollowerCommand, FollowerInput, FollowerLaw};
pub use leader_law::{LeaderCommand, LeaderLaw};
pub use packet::{Downlink, Uplink};
pub use settings::{PebVariant, Scheme, SchemeSettings};
