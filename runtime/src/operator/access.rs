//! Who may use the operator endpoint: the bearer token, the bind address, and
//! the browser's cross-origin protections.
//!
//! Requests fall in three classes:
//! - the console's page and its assets (`GET /`, `/console.js`,
//!   `/console.css`, `/favicon.svg`): static, no state and no secret, open whenever anything is;
//! - status (`GET /status`, `GET /events`): open on a loopback bind, the token
//!   elsewhere;
//! - control (every `POST`, `GET /access`, anything else): the token whenever
//!   one is configured.
//!
//! Two checks keep a web page in the operator's browser from driving the
//! endpoint behind the operator's back: a state-changing request whose
//! `Origin` is not the endpoint itself is refused (cross-site request forgery;
//! it matters most on an open loopback endpoint, where no token stops it), and
//! on a loopback bind a `Host` that is not an IP address or `localhost` is
//! refused (DNS rebinding: a foreign name made to resolve to 127.0.0.1).

use super::{console, Reply};
use crate::config::ConfigError;
use crate::keyfile::KeyFileError;
use crate::token::OperatorToken;
use axum::extract::{ConnectInfo, Request, State};
use axum::http::{header, HeaderMap, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::Json;
use std::net::{IpAddr, SocketAddr};
use std::path::Path;
use std::sync::Arc;
use tracing::warn;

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

/// What a request asks for, as far as access goes (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Class {
    Page,
    Status,
    Control,
}

fn class(method: &Method, path: &str) -> Class {
    let read = method == Method::GET || method == Method::HEAD;
    if !read {
        Class::Control
    } else if console::is_asset(path) {
        Class::Page
    } else if path == "/status" || path == "/events" {
        Class::Status
    } else {
        Class::Control
    }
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
    /// - with a token, loopback: control needs it, status and the page do not;
    /// - with a token, elsewhere: control and status need it, the page does not;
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
        match (&self.token, self.loopback) {
            (None, loopback) => !loopback,
            (Some(_), loopback) => match class(method, path) {
                Class::Page => false,
                Class::Status => !loopback,
                Class::Control => true,
            },
        }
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

    /// `Ok` unless the request comes from a browser page that is not this
    /// endpoint's (see the module docs).
    fn check_origin(&self, method: &Method, headers: &HeaderMap) -> Result<(), String> {
        let host = headers.get(header::HOST).and_then(|h| h.to_str().ok());
        if self.loopback {
            if let Some(h) = host.filter(|h| !local_host_name(h)) {
                return Err(format!("Host `{h}` is not an IP address or localhost; this loopback endpoint answers only to those (DNS rebinding)"));
            }
        }
        if method == Method::GET || method == Method::HEAD {
            return Ok(());
        }
        let Some(origin) = headers.get(header::ORIGIN) else {
            return Ok(());
        };
        let origin = origin.to_str().unwrap_or("<not text>");
        match host {
            Some(h) if origin == format!("http://{h}") => Ok(()),
            _ => Err(format!(
                "cross-origin request refused: a page from {origin} may not operate this endpoint"
            )),
        }
    }
}

/// Whether the `Host` header names an IP address or `localhost` (with or
/// without a port).
fn local_host_name(host: &str) -> bool {
    let name = match host.strip_prefix('[') {
        Some(v6) => v6.split(']').next().unwrap_or(""),
        None => host.rsplit_once(':').map_or(host, |(n, _)| n),
    };
    name.parse::<IpAddr>().is_ok()
        || name.eq_ignore_ascii_case("localhost")
        || name.to_ascii_lowercase().ends_with(".localhost")
}

fn refuse(access: &Access, req: &Request, code: StatusCode, why: String) -> Response {
    let peer = req
        .extensions()
        .get::<ConnectInfo<SocketAddr>>()
        .map(|c| c.0.to_string());
    warn!(side = access.side, event = "operator-auth", peer = peer.as_deref().unwrap_or("?"), method = %req.method(), path = req.uri().path(), reason = %why, "operator request refused");
    let reply = Json(Reply {
        ok: false,
        error: Some(why),
    });
    if code == StatusCode::UNAUTHORIZED {
        (
            code,
            [(header::WWW_AUTHENTICATE, "Bearer realm=\"teleop\"")],
            reply,
        )
            .into_response()
    } else {
        (code, reply).into_response()
    }
}

/// The middleware: the request goes on to its handler only if [`Access`] allows it.
pub(super) async fn authorize(
    State(access): State<Arc<Access>>,
    req: Request,
    next: Next,
) -> Response {
    if let Err(why) = access.check_origin(req.method(), req.headers()) {
        return refuse(&access, &req, StatusCode::FORBIDDEN, why);
    }
    if !access.needs_token(req.method(), req.uri().path()) {
        return next.run(req).await;
    }
    let presented = req
        .headers()
        .get(header::AUTHORIZATION)
        .map(|v| v.as_bytes());
    match access.check(presented) {
        Ok(()) => next.run(req).await,
        Err(why) => refuse(&access, &req, StatusCode::UNAUTHORIZED, why),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    #[test]
    fn the_policy_follows_the_bind_and_the_token() {
        let t = OperatorToken::random();
        let bearer = format!("Bearer {}", t.as_str());
        let (get, post) = (Method::GET, Method::POST);
        let local = Access::new("leader", Some(t.clone()), true);
        assert!(!local.needs_token(&get, "/status"));
        assert!(!local.needs_token(&Method::HEAD, "/status"));
        assert!(!local.needs_token(&get, "/events"));
        assert!(!local.needs_token(&get, "/"));
        assert!(!local.needs_token(&get, "/console.js"));
        assert!(local.needs_token(&post, "/switch-on"));
        assert!(local.needs_token(&post, "/status"));
        assert!(local.needs_token(&post, "/"));
        assert!(local.needs_token(&get, "/access"));
        assert!(local.needs_token(&get, "/other"));
        let remote = Access::new("leader", Some(t.clone()), false);
        assert!(remote.needs_token(&get, "/status"));
        assert!(remote.needs_token(&get, "/events"));
        assert!(!remote.needs_token(&get, "/"));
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
        assert!(!open.needs_token(&get, "/access"));
        let exposed = Access::new("follower", None, false);
        assert!(exposed.needs_token(&get, "/status"));
        assert!(exposed.needs_token(&get, "/"));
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

    fn headers(host: Option<&str>, origin: Option<&str>) -> HeaderMap {
        let mut h = HeaderMap::new();
        if let Some(v) = host {
            h.insert(header::HOST, HeaderValue::from_str(v).unwrap());
        }
        if let Some(v) = origin {
            h.insert(header::ORIGIN, HeaderValue::from_str(v).unwrap());
        }
        h
    }

    #[test]
    fn foreign_pages_and_rebound_names_are_refused() {
        let local = Access::new("leader", None, true);
        let post = Method::POST;
        for host in [
            "127.0.0.1:7701",
            "localhost:7701",
            "LOCALHOST",
            "[::1]:7701",
            "a.localhost:1",
        ] {
            assert!(local
                .check_origin(&post, &headers(Some(host), None))
                .is_ok());
        }
        assert!(local.check_origin(&post, &headers(None, None)).is_ok());
        let e = local
            .check_origin(&Method::GET, &headers(Some("evil.example:7701"), None))
            .unwrap_err();
        assert!(e.contains("DNS rebinding"), "{e}");
        let same = headers(Some("127.0.0.1:7701"), Some("http://127.0.0.1:7701"));
        assert!(local.check_origin(&post, &same).is_ok());
        let foreign = headers(Some("127.0.0.1:7701"), Some("http://evil.example"));
        let e = local.check_origin(&post, &foreign).unwrap_err();
        assert!(e.contains("cross-origin"), "{e}");
        // reading is left to the browser's same-origin policy
        assert!(local.check_origin(&Method::GET, &foreign).is_ok());
        let null = headers(Some("127.0.0.1:7701"), Some("null"));
        assert!(local.check_origin(&post, &null).is_err());
        // off loopback a host name is how operators reach it
        let remote = Access::new("leader", Some(OperatorToken::random()), false);
        let named = headers(Some("leader.lan:7701"), Some("http://leader.lan:7701"));
        assert!(remote.check_origin(&post, &named).is_ok());
    }
}
