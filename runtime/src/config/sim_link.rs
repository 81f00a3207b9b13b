//! `[sim_link]`: the link between the stations in `teleop sim`, a one-way
//! delay with jitter per direction in simulated time.

use super::{Checker, ConfigError};
use serde::{Deserialize, Serialize};

/// One-way delay of each direction: `delay_ms` plus a jitter drawn
/// uniformly from `0 ..= jitter_ms` per message, deterministic for the run's
/// seed; messages keep their order.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimLinkConfig {
    /// Leader → follower base delay (ms), 0 ..= 1000.
    pub leader_to_follower_ms: f64,
    /// Follower → leader base delay (ms), 0 ..= 1000.
    pub follower_to_leader_ms: f64,
    /// Jitter added to each message (ms), 0 ..= 1000.
    pub jitter_ms: f64,
}

impl Default for SimLinkConfig {
    /// A building LAN as in 000 §5: 0.8 ms plus up to 0.4 ms, about 1 ms each way.
    fn default() -> Self {
        Self {
            leader_to_follower_ms: 0.8,
            follower_to_leader_ms: 0.8,
            jitter_ms: 0.4,
        }
    }
}

impl SimLinkConfig {
    /// Check every value against its range.
    ///
    /// # Errors
    /// [`ConfigError::OutOfRange`] naming the key.
    pub fn validate(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        c.range(
            "sim_link.leader_to_follower_ms",
            self.leader_to_follower_ms,
            0.0,
            1000.0,
        )?;
        c.range(
            "sim_link.follower_to_leader_ms",
            self.follower_to_leader_ms,
            0.0,
            1000.0,
        )?;
        c.range("sim_link.jitter_ms", self.jitter_ms, 0.0, 1000.0)
    }
}
