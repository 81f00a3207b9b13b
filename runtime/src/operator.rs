//! The local operator endpoint (HTTP + JSON, axum): `GET /status`,
//! `POST /switch-on`, `/switch-off`, `/read`, `/stop`.
//!
//! With an operator token ([`crate::token`]) every request but `GET /status`
//! on a loopback bind needs `Authorization: Bearer <token>`; without it, or
//! with a wrong one, the answer is 401 with a JSON error, and the request never
//! reaches its handler, so nothing is sent to the control thread.
//!
//! Commands reach the control thread through a wait-free ring; the reply waits
//! (asynchronously, up to 1 s) for the control thread to acknowledge the
//! command's sequence number in its status snapshot.

use crate::bridge::{CommandRequest, OperatorCommand, Status, StatusReport};
use crate::config::ConfigError;
use crate::keyfile::KeyFileError;
use crate::link::SharedLinkStats;
use crate::realtime::RealtimeReport;
use crate::token::OperatorToken;
use axum::extract::{ConnectInfo, Request, State};
use axum::http::{header, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Serialize;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;
use teleop_protocol::safety::Refused;
use tokio::sync::watch;
use tracing::warn;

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
            realtime: OnceLock::new(),
            link_auth: OnceLock::new(),
        }
    }

    /// Record the real-time set-up in effect, shown in `/status` (set once, at start).
    pub fn set_realtime(&self, r: RealtimeReport) {
        let _ = self.realtime.set(r);
    }

    /// Record how the link is secured, shown in `/status` (set once, at start).
    pub fn set_link_auth(&self, a: crate::bridge::LinkAuth) {
        let _ = self.link_auth.set(a);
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
        let mut r = StatusReport::new(self.side, &self.snapshot(), link);
        r.realtime = self.realtime.get().cloned();
        r.link_auth = self.link_auth.get().cloned();
        r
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

async fn stop(State(op): State<Arc<Operator>>) -> (StatusCode, Json<Reply>) {
    op.stop();
    reply(Reply {
        ok: true,
        error: None,
    })
}

/// Why an operator endpoint cannot be served as configured.
#[derive(Debug, thiserror::Error)]
pub enum EndpointError {
    /// The address does not parse.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The token file is unusable.
    #[error(transparent)]
    Token(#[from] KeyFileError),
    /// Reachable from other hosts without a token.
    #[error("{file}: the operator endpoint {addr} is not a loopback address and `{key}` is not set, so anyone who can reach it could switch the amplifiers on; create a token with `teleop keygen --operator operator.token` and set `{key} = \"operator.token\"`, or bind the endpoint to 127.0.0.1")]
    Unprotected {
        /// Configuration file.
        file: String,
        /// The configured endpoint address.
        addr: SocketAddr,
        /// The key to set.
        key: String,
    },
}

/// Who may use the endpoint.
#[derive(Debug, Clone)]
pub struct Access {
    side: &'static str,
    token: Option<OperatorToken>,
    loopback: bool,
}

impl Access {
    /// The policy for a `side` daemon's endpoint bound to a loopback address
    /// (`loopback`) or not:
    /// - with a token, loopback: every request but `GET /status` needs it;
    /// - with a token, elsewhere: every request needs it;
    /// - without a token, loopback: everything is open;
    /// - without a token, elsewhere: everything is refused (the daemon
    ///   refuses to start like that; this is only the fallback).
    pub fn new(side: &'static str, token: Option<OperatorToken>, loopback: bool) -> Self {
        Self {
            side,
            token,
            loopback,
        }
    }

    /// The policy of the `side` daemon's endpoint at `addr`, with the token in
    /// `token_file` if any (`file` names the configuration in messages). Logs a
    /// warning when the endpoint is open to anyone on the host.
    ///
    /// # Errors
    /// [`EndpointError`] for an address that does not parse, an unusable token
    /// file, or a non-loopback address without a token file.
    pub fn configure(
        side: &'static str,
        file: &str,
        addr: &str,
        token_file: Option<&Path>,
    ) -> Result<Self, EndpointError> {
        let key = format!("{side}_daemon.operator_token_file");
        let addr: SocketAddr = addr.parse().map_err(|_| ConfigError::Invalid {
            file: file.into(),
            key: format!("{side}_daemon.operator"),
            message: format!("{addr:?} is not an address like 127.0.0.1:7701"),
        })?;
        let token = token_file.map(crate::token::load).transpose()?;
        let loopback = addr.ip().is_loopback();
        if token.is_none() && !loopback {
            return Err(EndpointError::Unprotected {
                file: file.into(),
                addr,
                key,
            });
        }
        if token.is_none() {
            warn!(side, event = "operator-auth", "the operator endpoint has no token: anyone on this host can switch the amplifiers on; set {key} (teleop keygen --operator FILE)");
        }
        Ok(Self::new(side, token, loopback))
    }

    /// Whether requests are checked against a token.
    pub fn protected(&self) -> bool {
        self.token.is_some()
    }

    fn needs_token(&self, method: &Method, path: &str) -> bool {
        let status = path == "/status" && (method == Method::GET || method == Method::HEAD);
        !(self.loopback && (self.token.is_none() || status))
    }

    /// `Ok` if `authorization` (the header's value) carries the token.
    fn check(&self, authorization: Option<&[u8]>) -> Result<(), String> {
        let key = format!("{}_daemon.operator_token_file", self.side);
        let Some(token) = &self.token else {
            return Err(format!(
                "this endpoint is not on loopback and has no operator token; set {key}"
            ));
        };
        let Some(value) = authorization else {
            return Err(format!(
                "missing `Authorization: Bearer <token>` header; the token is in the file named by {key}"
            ));
        };
        let presented = match value.iter().position(|&b| b == b' ') {
            Some(i) if value[..i].eq_ignore_ascii_case(b"bearer") => value[i + 1..].trim_ascii(),
            _ => return Err("`Authorization` header is not `Bearer <token>`".into()),
        };
        if token.verify(presented) {
            Ok(())
        } else {
            Err("wrong operator token".into())
        }
    }
}

async fn authorize(State(access): State<Arc<Access>>, req: Request, next: Next) -> Response {
    if !access.needs_token(req.method(), req.uri().path()) {
        return next.run(req).await;
    }
    let presented = req
        .headers()
        .get(header::AUTHORIZATION)
        .map(|v| v.as_bytes());
    match access.check(presented) {
        Ok(()) => next.run(req).await,
        Err(why) => {
            let peer = req
                .extensions()
                .get::<ConnectInfo<SocketAddr>>()
                .map(|c| c.0.to_string());
            warn!(side = access.side, event = "operator-auth", peer = peer.as_deref().unwrap_or("?"), method = %req.method(), path = req.uri().path(), reason = %why, "operator request refused");
            (
                StatusCode::UNAUTHORIZED,
                [(header::WWW_AUTHENTICATE, "Bearer realm=\"teleop\"")],
                Json(Reply {
                    ok: false,
                    error: Some(why),
                }),
            )
                .into_response()
        }
    }
}

/// The router, behind `access`.
pub fn router(op: Arc<Operator>, access: Access) -> Router {
    Router::new()
        .route("/status", get(status))
        .route("/switch-on", post(switch_on))
        .route("/switch-off", post(switch_off))
        .route("/read", post(read))
        .route("/stop", post(stop))
        .layer(axum::middleware::from_fn_with_state(
            Arc::new(access),
            authorize,
        ))
        .with_state(op)
}

/// `Refused` rendered for logs.
pub fn refused(r: Refused) -> String {
    r.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_policy_follows_the_bind_and_the_token() {
        let t = OperatorToken::random();
        let bearer = format!("Bearer {}", t.as_str());
        let (get, post) = (Method::GET, Method::POST);
        let local = Access::new("leader", Some(t.clone()), true);
        assert!(!local.needs_token(&get, "/status"));
        assert!(!local.needs_token(&Method::HEAD, "/status"));
        assert!(local.needs_token(&post, "/switch-on"));
        assert!(local.needs_token(&post, "/status"));
        assert!(local.needs_token(&get, "/other"));
        let remote = Access::new("leader", Some(t.clone()), false);
        assert!(remote.needs_token(&get, "/status"));
        assert!(remote.check(Some(bearer.as_bytes())).is_ok());
        let loose = format!("BEARER   {}  ", t.as_str());
        assert!(remote.check(Some(loose.as_bytes())).is_ok());
        assert!(remote.check(Some(t.as_str().as_bytes())).is_err());
        assert!(remote
            .check(None)
            .unwrap_err()
            .contains("leader_daemon.operator_token_file"));
        let open = Access::new("follower", None, true);
        assert!(!open.needs_token(&post, "/switch-on"));
        let exposed = Access::new("follower", None, false);
        assert!(exposed.needs_token(&get, "/status"));
        assert!(exposed.check(Some(bearer.as_bytes())).is_err());
        for addr in [
            "0.0.0.0:0",
            "[::]:7701",
            "192.0.2.1:7701",
            "[::ffff:127.0.0.1]:1",
        ] {
            let e = Access::configure("follower", "f.toml", addr, None).unwrap_err();
            assert!(matches!(e, EndpointError::Unprotected { .. }), "{e}");
        }
        for addr in ["127.0.0.1:0", "127.0.0.2:7701", "[::1]:7701"] {
            assert!(!Access::configure("leader", "l.toml", addr, None)
                .unwrap()
                .protected());
        }
        let e = Access::configure("leader", "l.toml", "localhost:1", None).unwrap_err();
        assert!(e.to_string().contains("leader_daemon.operator"), "{e}");
    }
}
