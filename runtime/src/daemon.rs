//! Starting and stopping a daemon: the control thread, the link task, the
//! operator endpoint and the logger, joined by preallocated wait-free
//! structures. Used by the `leader` and `follower` executables and by
//! `teleop demo`, which hosts both in one process.

mod cli;
mod error;
mod parts;
mod security;
mod start;

pub use cli::{main, Options, Which};
pub use error::{report, DaemonError};
pub use security::{session_parameters, state_limits};
pub use start::{start_follower, start_follower_with, start_leader, start_leader_with};

use crate::bridge::{Status, Truth};
use crate::link::SharedLinkStats;
use crate::node::Ended;
use crate::operator::Operator;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::watch;
use tracing::{info, warn};

/// A running daemon.
pub struct Running {
    /// The operator interface (also served over HTTP).
    pub operator: Arc<Operator>,
    /// Where the operator endpoint listens.
    pub operator_addr: SocketAddr,
    /// Leader: where it listens for the follower.
    pub link_addr: Option<SocketAddr>,
    /// Simulator ground truth, updated every tick.
    pub truth: triple_buffer::Output<Truth>,
    side: &'static str,
    /// The link's statistics (the recording samples them).
    pub link_stats: SharedLinkStats,
    /// Control-clock time 0 as Unix time (ns), the recording's `log_time` base.
    pub epoch_unix_ns: u64,
    stop_tx: watch::Sender<bool>,
    control: Option<std::thread::JoinHandle<Ended>>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Running {
    /// Ask for a graceful stop.
    pub fn stop(&self) {
        self.stop_tx.send_replace(true);
    }

    /// Wait for a stop (operator `/stop`, [`Running::stop`], Ctrl-C or
    /// SIGTERM, or the leader's stop under `follower_daemon.on_leader_stop =
    /// "exit"`), then shut down: amplifiers off, shutdown notice to the
    /// partner, sockets closed; logs the stop and its end. A control
    /// thread that died ([`Ended::Died`]) stops the daemon too, and is
    /// returned so the executable exits with an error (a service manager
    /// then restarts it).
    pub async fn wait(mut self) -> Ended {
        let mut rx = self.stop_tx.subscribe();
        let side = self.side;
        // A service manager stops with SIGTERM: the same graceful stop as Ctrl-C.
        let term = async {
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(mut s) => {
                    s.recv().await;
                }
                Err(e) => {
                    warn!(side, event = "stop", error = %e, "SIGTERM not handled");
                    std::future::pending::<()>().await;
                }
            }
        };
        let why = tokio::select! {
            _ = rx.wait_for(|s| *s) => "a stop request (operator /stop, the leader's stop with on_leader_stop = \"exit\", or the control thread's death)",
            _ = tokio::signal::ctrl_c() => "Ctrl-C (SIGINT)",
            () = term => "SIGTERM",
        };
        self.stop_tx.send_replace(true);
        info!(
            side,
            event = "stop",
            "{side} stopping on {why}: amplifiers off, shutdown notice to the partner"
        );
        let mut ended = Ended::Stopped;
        if let Some(h) = self.control.take() {
            ended = match tokio::task::spawn_blocking(move || h.join()).await {
                Ok(Ok(e)) => e,
                _ => Ended::Died,
            };
        }
        for t in self.tasks.drain(..) {
            let _ = tokio::time::timeout(Duration::from_secs(3), t).await;
        }
        info!(side, event = "stop", "{side} stopped");
        ended
    }

    /// The latest status snapshot.
    pub fn status(&self) -> Status {
        self.operator.snapshot()
    }
}

/// What a caller adds to a daemon beyond its configuration.
#[derive(Default)]
pub struct Hooks {
    /// Where the control thread sends its recording ([`crate::record`]).
    pub record: Option<rtrb::Producer<crate::record::Record>>,
}
