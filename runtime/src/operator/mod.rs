//! The local operator endpoint (HTTP + JSON, axum): `GET /status`,
//! `POST /switch-on`, `/switch-off`, `/read`, `/stop`, `/gains` (run-time
//! gains, `PROTOCOL.md` §10); the browser console at
//! `GET /` with its live stream `GET /events` ([`console`]); `GET /access`,
//! which answers 200 only to a request that may operate.
//!
//! With an operator token ([`crate::token`]) every control request needs
//! `Authorization: Bearer <token>`, and off loopback status does too
//! ([`access`] has the rules); without it, or with a wrong one, the answer is
//! 401 with a JSON error, and the request never reaches its handler, so
//! nothing is sent to the control thread.
//!
//! Commands reach the control thread through a wait-free ring; the reply waits
//! (asynchronously, up to 1 s) for the control thread to acknowledge the
//! command's sequence number in its status snapshot.

mod access;
pub mod console;

pub use access::{Access, EndpointError};

use crate::bridge::{CommandRequest, OperatorCommand, Status, StatusReport, ACKS};
use crate::gains::GainRequest;
use crate::link::SharedLinkStats;
use crate::realtime::RealtimeReport;
use axum::extract::rejection::JsonRejection;
use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Serialize;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;
use teleop_protocol::safety::Refused;
use teleop_sim::ToolKinematics;
use tokio::sync::watch;

/// Shared by the endpoint's handlers (and by in-process callers such as `teleop demo`).
pub struct Operator {
    side: &'static str,
    commands: tokio::sync::Mutex<rtrb::Producer<CommandRequest>>,
    seq: AtomicU64,
    status: Mutex<triple_buffer::Output<Status>>,
    link: SharedLinkStats,
    stop: watch::Sender<bool>,
    realtime: OnceLock<RealtimeReport>,
    link_auth: OnceLock<crate::bridge::LinkAuth>,
    kinematics: OnceLock<ToolKinematics>,
    recording: OnceLock<String>,
    /// The control clock's zero (`time_us` counts from it).
    epoch: std::time::Instant,
}

/// How long a snapshot may stand still before `/status` says the control
/// thread is not answering (it publishes every tick).
const NOT_ANSWERING: Duration = Duration::from_secs(1);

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
    /// The endpoint state for one daemon whose control clock started at
    /// `epoch`: every command is stamped with its time of issue on that
    /// clock, from the first request the endpoint serves.
    pub fn new(
        side: &'static str,
        commands: rtrb::Producer<CommandRequest>,
        status: triple_buffer::Output<Status>,
        link: SharedLinkStats,
        stop: watch::Sender<bool>,
        epoch: std::time::Instant,
    ) -> Self {
        Self {
            side,
            commands: tokio::sync::Mutex::new(commands),
            seq: AtomicU64::new(1),
            status: Mutex::new(status),
            link,
            stop,
            realtime: OnceLock::new(),
            link_auth: OnceLock::new(),
            kinematics: OnceLock::new(),
            recording: OnceLock::new(),
            epoch,
        }
    }

    /// Record the real-time set-up in effect, shown in `/status` (set once, at start).
    pub fn set_realtime(&self, r: RealtimeReport) {
        let _ = self.realtime.set(r);
    }

    /// The control clock now (µs).
    fn clock_us(&self) -> u64 {
        self.epoch.elapsed().as_micros() as u64
    }

    /// Record how the link is secured, shown in `/status` (set once, at start).
    pub fn set_link_auth(&self, a: crate::bridge::LinkAuth) {
        let _ = self.link_auth.set(a);
    }

    /// Record the arm's geometry, for the console's stick view (set once, at
    /// start; [`console::kinematics`] reads it from the configuration).
    pub fn set_kinematics(&self, k: ToolKinematics) {
        let _ = self.kinematics.set(k);
    }

    /// Name the MCAP file the daemon records to, shown in `/status` (set once, at start).
    pub fn set_recording(&self, file: String) {
        let _ = self.recording.set(file);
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
        let s = self.snapshot();
        let mut r = StatusReport::new(self.side, &s, link);
        // The thread publishes every tick: a snapshot a second behind the
        // control clock is one it no longer writes.
        let behind = self
            .epoch
            .elapsed()
            .saturating_sub(Duration::from_micros(s.time_us));
        if !s.finished && s.time_us > 0 && behind > NOT_ANSWERING {
            r.control_thread = "not answering";
        }
        r.realtime = self.realtime.get().cloned();
        r.link_auth = self.link_auth.get().cloned();
        if let Some(rec) = r.recording.as_mut() {
            rec.file = self.recording.get().cloned();
        }
        r
    }

    /// Hand a command to the control thread and wait for its verdict.
    pub async fn command(&self, command: OperatorCommand) -> Reply {
        let seq = self.seq.fetch_add(1, Ordering::Relaxed);
        if self
            .commands
            .lock()
            .await
            .push(CommandRequest {
                seq,
                command,
                issued_us: Some(self.clock_us()),
            })
            .is_err()
        {
            return Reply {
                ok: false,
                error: Some("control thread is not taking commands".into()),
            };
        }
        for _ in 0..1000 {
            let s = self.snapshot();
            // This command's own slot: several handled in one tick each
            // keep their verdict.
            match s.acks[(seq % ACKS as u64) as usize] {
                (n, verdict) if n == seq => {
                    return Reply {
                        ok: verdict.is_none(),
                        error: verdict.map(|r| r.to_string()),
                    }
                }
                (n, _) if n > seq => {
                    return Reply {
                        ok: false,
                        error: Some(format!(
                            "the control thread handled this command, but {ACKS} later ones overwrote its answer: check /status"
                        )),
                    }
                }
                _ => {}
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

    /// Hand a gain request (`POST /gains`) to the control thread and wait
    /// until it is settled: the follower's answer takes a round trip, and
    /// the control thread gives up on it after
    /// [`crate::gains::ANSWER_TIMEOUT_US`]. Returns the HTTP status and the reply.
    pub async fn gains(&self, req: GainRequest) -> (StatusCode, Reply) {
        let refused = |code, error: String| {
            (
                code,
                Reply {
                    ok: false,
                    error: Some(error),
                },
            )
        };
        if req == GainRequest::default() {
            return refused(
                StatusCode::UNPROCESSABLE_ENTITY,
                "nothing to change: give any of force_gain, target_inertia, target_damping, target_stiffness (3 numbers each, SI)".into(),
            );
        }
        let seq = self.seq.fetch_add(1, Ordering::Relaxed);
        let command = OperatorCommand::Gains(req);
        if self
            .commands
            .lock()
            .await
            .push(CommandRequest {
                seq,
                command,
                issued_us: Some(self.clock_us()),
            })
            .is_err()
        {
            return refused(
                StatusCode::SERVICE_UNAVAILABLE,
                "control thread is not taking commands".into(),
            );
        }
        for _ in 0..3000 {
            let s = self.snapshot();
            // This request's own slot: requests settled in one tick each
            // keep their verdict (a later success must not answer for it).
            match s.gains_acks[(seq % ACKS as u64) as usize] {
                (n, Some(r)) if n == seq => {
                    return refused(
                        if r.is_bad_request() {
                            StatusCode::UNPROCESSABLE_ENTITY
                        } else {
                            StatusCode::CONFLICT
                        },
                        r.to_string(),
                    )
                }
                (n, None) if n == seq => {
                    return (
                        StatusCode::OK,
                        Reply {
                            ok: true,
                            error: None,
                        },
                    )
                }
                (n, _) if n > seq => {
                    return refused(
                        StatusCode::SERVICE_UNAVAILABLE,
                        format!("the control thread settled this request, but {ACKS} later ones overwrote its answer: check /status"),
                    )
                }
                _ => {}
            }
            if s.finished {
                break;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        refused(
            StatusCode::SERVICE_UNAVAILABLE,
            "control thread did not answer".into(),
        )
    }

    /// Start a graceful stop.
    pub fn stop(&self) {
        self.stop.send_replace(true);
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

/// `POST /gains` with a JSON body of any of `force_gain`, `target_inertia`,
/// `target_damping`, `target_stiffness` (three numbers each, SI): 200 once
/// the follower agreed and the ramp started; 422 for a value out of bounds
/// (the message gives the range) or a body that is not such JSON; 409 when
/// the session refuses (link down, a change in progress, the follower's
/// refusal, or asked of the follower).
async fn gains(
    State(op): State<Arc<Operator>>,
    body: Result<Json<GainRequest>, JsonRejection>,
) -> (StatusCode, Json<Reply>) {
    let req = match body {
        Ok(Json(r)) => r,
        Err(e) => {
            return (
                StatusCode::UNPROCESSABLE_ENTITY,
                Json(Reply {
                    ok: false,
                    error: Some(format!(
                        "the body must be JSON such as {{\"force_gain\": [0.01, 0.01, 0.01]}} with any of force_gain, target_inertia, target_damping, target_stiffness (3 numbers each, SI): {}",
                        e.body_text()
                    )),
                }),
            )
        }
    };
    let (code, r) = op.gains(req).await;
    (code, Json(r))
}

/// What `GET /access` answers to a request the middleware let through.
#[derive(Debug, Serialize)]
struct AccessReply {
    side: &'static str,
    control: bool,
    /// Whether the endpoint checks a token (false: open to anyone on this host).
    protected: bool,
}

async fn access_reply(State((op, protected)): State<(Arc<Operator>, bool)>) -> Json<AccessReply> {
    Json(AccessReply {
        side: op.side,
        control: true,
        protected,
    })
}

async fn stop(State(op): State<Arc<Operator>>) -> (StatusCode, Json<Reply>) {
    op.stop();
    reply(Reply {
        ok: true,
        error: None,
    })
}

/// The router, behind `access`.
pub fn router(op: Arc<Operator>, access: Access) -> Router {
    let protected = access.protected();
    Router::new()
        .route("/access", get(access_reply))
        .with_state((op.clone(), protected))
        .merge(console::routes())
        .route("/status", get(status))
        .route("/switch-on", post(switch_on))
        .route("/switch-off", post(switch_off))
        .route("/read", post(read))
        .route("/gains", post(gains))
        .route("/stop", post(stop))
        .layer(axum::middleware::from_fn_with_state(
            Arc::new(access),
            access::authorize,
        ))
        .layer(axum::middleware::map_response(console::security_headers))
        .with_state(op)
}

/// `Refused` rendered for logs.
pub fn refused(r: Refused) -> String {
    r.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `/status` says when the control thread no longer publishes: a
    /// snapshot over a second behind the control clock is `not answering`,
    /// a fresh one `running`, a finished one `stopped`.
    #[test]
    fn status_tells_a_control_thread_that_stopped_publishing() {
        let (commands, _rx) = rtrb::RingBuffer::new(4);
        let (mut input, output) = triple_buffer::triple_buffer(&Status::default());
        let (stop, _) = watch::channel(false);
        let epoch = std::time::Instant::now() - Duration::from_secs(5);
        let op = Operator::new(
            "follower",
            commands,
            output,
            SharedLinkStats::default(),
            stop,
            epoch,
        );
        assert_eq!(op.report().control_thread, "starting");
        input.write(Status {
            time_us: 2_000_000,
            ..Status::default()
        });
        assert_eq!(op.report().control_thread, "not answering");
        let now_us = epoch.elapsed().as_micros() as u64;
        input.write(Status {
            time_us: now_us,
            ..Status::default()
        });
        assert_eq!(op.report().control_thread, "running");
        input.write(Status {
            time_us: 1,
            finished: true,
            ..Status::default()
        });
        assert_eq!(op.report().control_thread, "stopped");
    }
}
