//! The local operator endpoint (HTTP + JSON, axum): `GET /status`,
//! `POST /switch-on`, `/switch-off`, `/read`, `/stop`.
//!
//! Commands reach the control thread through a wait-free ring; the reply waits
//! (asynchronously, up to 1 s) for the control thread to acknowledge the
//! command's sequence number in its status snapshot.

use crate::bridge::{CommandRequest, OperatorCommand, Status, StatusReport};
use crate::link::SharedLinkStats;
use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Serialize;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use teleop_protocol::safety::Refused;
use tokio::sync::watch;

/// Shared by the endpoint's handlers (and by in-process callers such as `teleop demo`).
pub struct Operator {
    side: &'static str,
    commands: tokio::sync::Mutex<rtrb::Producer<CommandRequest>>,
    seq: AtomicU64,
    status: Mutex<triple_buffer::Output<Status>>,
    link: SharedLinkStats,
    stop: watch::Sender<bool>,
}

/// Outcome of an operator command.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Reply {
    /// Carried out.
    pub ok: bool,
    /// Why not.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl Operator {
    /// The endpoint state for one daemon.
    pub fn new(
        side: &'static str,
        commands: rtrb::Producer<CommandRequest>,
        status: triple_buffer::Output<Status>,
        link: SharedLinkStats,
        stop: watch::Sender<bool>,
    ) -> Self {
        Self {
            side,
            commands: tokio::sync::Mutex::new(commands),
            seq: AtomicU64::new(1),
            status: Mutex::new(status),
            link,
            stop,
        }
    }

    /// The latest status snapshot.
    pub fn snapshot(&self) -> Status {
        *self.status.lock().unwrap_or_else(|p| p.into_inner()).read()
    }

    /// The status as `GET /status` shows it.
    pub fn report(&self) -> StatusReport {
        let link = self
            .link
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .summary();
        StatusReport::new(self.side, &self.snapshot(), link)
    }

    /// Hand a command to the control thread and wait for its verdict.
    pub async fn command(&self, command: OperatorCommand) -> Reply {
        let seq = self.seq.fetch_add(1, Ordering::Relaxed);
        if self
            .commands
            .lock()
            .await
            .push(CommandRequest { seq, command })
            .is_err()
        {
            return Reply {
                ok: false,
                error: Some("control thread is not taking commands".into()),
            };
        }
        for _ in 0..1000 {
            let s = self.snapshot();
            if s.ack.0 >= seq {
                return match s.ack {
                    (n, Some(r)) if n == seq => Reply {
                        ok: false,
                        error: Some(r.to_string()),
                    },
                    _ => Reply {
                        ok: true,
                        error: None,
                    },
                };
            }
            if s.finished {
                break;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        Reply {
            ok: false,
            error: Some("control thread did not answer".into()),
        }
    }

    /// Start a graceful stop.
    pub fn stop(&self) {
        let _ = self.stop.send(true);
    }
}

fn reply(r: Reply) -> (StatusCode, Json<Reply>) {
    (
        if r.ok {
            StatusCode::OK
        } else {
            StatusCode::CONFLICT
        },
        Json(r),
    )
}

async fn status(State(op): State<Arc<Operator>>) -> Json<StatusReport> {
    Json(op.report())
}

async fn switch_on(State(op): State<Arc<Operator>>) -> (StatusCode, Json<Reply>) {
    reply(op.command(OperatorCommand::SwitchOn).await)
}

async fn switch_off(State(op): State<Arc<Operator>>) -> (StatusCode, Json<Reply>) {
    reply(op.command(OperatorCommand::SwitchOff).await)
}

async fn read(State(op): State<Arc<Operator>>) -> (StatusCode, Json<Reply>) {
    reply(op.command(OperatorCommand::Read).await)
}

async fn stop(State(op): State<Arc<Operator>>) -> (StatusCode, Json<Reply>) {
    op.stop();
    reply(Reply {
        ok: true,
        error: None,
    })
}

/// The router.
pub fn router(op: Arc<Operator>) -> Router {
    Router::new()
        .route("/status", get(status))
        .route("/switch-on", post(switch_on))
        .route("/switch-off", post(switch_off))
        .route("/read", post(read))
        .route("/stop", post(stop))
        .with_state(op)
}

/// `Refused` rendered for logs.
pub fn refused(r: Refused) -> String {
    r.to_string()
}
