//! `[realtime]`: how the daemons' threads are scheduled, and the loop's
//! timing limits.

use super::{Checker, ConfigError};
use serde::{Deserialize, Serialize};

/// How strictly a daemon applies its real-time set-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RealtimeMode {
    /// Refuse to start unless every step is permitted; the error names the
    /// capability or the rlimit to grant.
    Require,
    /// Apply what is permitted, log one warning naming the rest, and go on.
    #[default]
    Try,
    /// Touch nothing: the threads keep the scheduling they were started with.
    Off,
}

/// Scheduling policy of the control thread (the network threads get the same).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Scheduling {
    /// `SCHED_FIFO` at `priority`: runs before every normal thread on its core.
    #[default]
    Fifo,
    /// `SCHED_OTHER`, the normal time-sharing policy.
    Other,
}

/// The daemons' control loops and their real-time set-up.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RealtimeConfig {
    /// A tick that starts later than this after its deadline is a deadline miss (ms), 0.1 ..= 1000.
    pub miss_threshold_ms: f64,
    /// Consecutive deadline misses that fault the control loop, 1 ..= 10000.
    pub max_miss_streak: u32,
    /// A single tick later than this powers down (ms), 1 ..= 10000. Absent: the
    /// link watchdog in effect (50 ms under FIFO, 250 ms otherwise): a freeze
    /// the partner's watchdog would call a dead link is one this side calls a
    /// stall. Tighter bounds tripped on this VM: its hypervisor deschedules a
    /// vCPU for 21-22 ms idle and 30 ms and more under load, which no guest
    /// priority prevents (README, "Real time").
    pub max_stall_ms: Option<f64>,
    /// `"require"`, `"try"` (default) or `"off"`.
    pub mode: RealtimeMode,
    /// `"fifo"` (default) or `"other"`.
    pub scheduling: Scheduling,
    /// `SCHED_FIFO` priority of the control thread, 1 ..= 99; the network
    /// threads run one below it (at least 1).
    pub priority: u8,
    /// Core the control thread is pinned to (index as in `/proc/cpuinfo`),
    /// 0 ..= 1023; absent: not pinned. The network threads are never pinned.
    pub cpu: Option<usize>,
    /// Lock all current and future memory (`mlockall(MCL_CURRENT | MCL_FUTURE)`),
    /// so that no page fault stalls the loop.
    pub lock_memory: bool,
    /// Timer slack of the daemon's threads (ns), 1 ..= 1e9 (`PR_SET_TIMERSLACK`;
    /// the kernel default is 50 µs; it only matters under `SCHED_OTHER`).
    pub timer_slack_ns: u64,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            miss_threshold_ms: 5.0,
            max_miss_streak: 5,
            max_stall_ms: None,
            mode: RealtimeMode::Try,
            scheduling: Scheduling::Fifo,
            priority: 80,
            cpu: None,
            lock_memory: true,
            timer_slack_ns: 1,
        }
    }
}

impl RealtimeConfig {
    /// Whether the threads are meant to run under `SCHED_FIFO` (mode not "off").
    pub fn wants_fifo(&self) -> bool {
        self.mode != RealtimeMode::Off && self.scheduling == Scheduling::Fifo
    }

    /// The set-up of the network (tokio) threads: the same policy one priority
    /// below the control thread (at least 1), not pinned, memory locking left
    /// to the control thread (it is process-wide).
    pub fn for_network(&self) -> Self {
        Self {
            priority: self.priority.saturating_sub(1).max(1),
            cpu: None,
            lock_memory: false,
            ..self.clone()
        }
    }
}

impl RealtimeConfig {
    /// Range-check every key.
    ///
    /// # Errors
    /// [`ConfigError::OutOfRange`] naming the key.
    pub fn validate(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        c.range(
            "realtime.miss_threshold_ms",
            self.miss_threshold_ms,
            0.1,
            1000.0,
        )?;
        c.range(
            "realtime.max_miss_streak",
            self.max_miss_streak as f64,
            1.0,
            10_000.0,
        )?;
        if let Some(ms) = self.max_stall_ms {
            c.range("realtime.max_stall_ms", ms, 1.0, 10_000.0)?;
        }
        let r = self;
        c.range("realtime.priority", r.priority as f64, 1.0, 99.0)?;
        if let Some(cpu) = r.cpu {
            c.range("realtime.cpu", cpu as f64, 0.0, 1023.0)?;
        }
        c.range("realtime.timer_slack_ns", r.timer_slack_ns as f64, 1.0, 1e9)?;
        Ok(())
    }
}
