//! `[sim_link]`: the link between the stations in `teleop sim`, in
//! simulated time, on the impairment model of `teleop_sim::impairment`
//! (the one `teleop netem` puts between real daemons).

use super::{Checker, ConfigError};
use serde::{Deserialize, Serialize};
use teleop_sim::impairment::ImpairmentParams;

/// One-way delay of each direction: `delay_ms` plus a jitter drawn
/// uniformly from `0 ..= jitter_ms` per message, and the impairments both
/// directions share (loss, bursts, duplication, reordering, a rate cap),
/// deterministic for the run's seed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimLinkConfig {
    /// Leader → follower base delay (ms), 0 ..= 1000.
    pub leader_to_follower_ms: f64,
    /// Follower → leader base delay (ms), 0 ..= 1000.
    pub follower_to_leader_ms: f64,
    /// Jitter added to each message (ms), 0 ..= 1000.
    pub jitter_ms: f64,
    /// Mean fraction of messages lost, 0 ..= 0.95.
    pub loss: f64,
    /// Mean length of a loss burst (messages), 1 ..= 1e6; 1 is independent
    /// loss, more is Gilbert-Elliott.
    pub burst: f64,
    /// Fraction of messages delivered twice, 0 ..= 1.
    pub duplicate: f64,
    /// Whether jitter may deliver messages out of order.
    pub reorder: bool,
    /// Bandwidth cap (bit/s), 0 ..= 1e12; 0 is none.
    pub rate_bps: f64,
    /// Longest wait in the rate cap's queue before a message is dropped
    /// (ms), 0 ..= 60000.
    pub max_queue_ms: f64,
}

impl Default for SimLinkConfig {
    /// A building LAN as in 000 §5: 0.8 ms plus up to 0.4 ms, about 1 ms
    /// each way; nothing lost, duplicated or reordered.
    fn default() -> Self {
        Self {
            leader_to_follower_ms: 0.8,
            follower_to_leader_ms: 0.8,
            jitter_ms: 0.4,
            loss: 0.0,
            burst: 1.0,
            duplicate: 0.0,
            reorder: false,
            rate_bps: 0.0,
            max_queue_ms: 1000.0,
        }
    }
}

impl SimLinkConfig {
    /// Check every value against its range.
    ///
    /// # Errors
    /// [`ConfigError`] naming the key.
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
        c.range("sim_link.jitter_ms", self.jitter_ms, 0.0, 1000.0)?;
        c.range("sim_link.loss", self.loss, 0.0, 0.95)?;
        c.range("sim_link.burst", self.burst, 1.0, 1e6)?;
        c.range("sim_link.duplicate", self.duplicate, 0.0, 1.0)?;
        c.range("sim_link.rate_bps", self.rate_bps, 0.0, 1e12)?;
        c.range("sim_link.max_queue_ms", self.max_queue_ms, 0.0, 60_000.0)?;
        for (key, delay) in [
            ("sim_link.leader_to_follower_ms", self.leader_to_follower_ms),
            ("sim_link.follower_to_leader_ms", self.follower_to_leader_ms),
        ] {
            self.impairment(delay)
                .validate()
                .map_err(|e| c.invalid(key, e.to_string()))?;
        }
        Ok(())
    }

    /// The impairment model of the direction with base delay `delay_ms` (ms).
    pub fn impairment(&self, delay_ms: f64) -> ImpairmentParams {
        let ms = 1e-3;
        ImpairmentParams {
            delay: delay_ms * ms,
            jitter: self.jitter_ms * ms,
            loss: self.loss,
            burst: self.burst,
            duplicate: self.duplicate,
            reorder: self.reorder,
            rate: self.rate_bps,
            max_queue: self.max_queue_ms * ms,
        }
    }
}
