//! Why a daemon could not start: one error naming the file, key or socket at fault.

use crate::config::ConfigError;
use crate::keyfile::KeyFileError;
use crate::operator;
use crate::realtime::{self, RealtimeError};

/// Why a daemon could not start.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Bad key file.
    #[error(transparent)]
    Key(#[from] KeyFileError),
    /// Keyed authentication, and this side's private key file does not exist.
    #[error("{file}: `{key}` = {path:?}{default}: no such file; create this host's key pair with `teleop keygen --identity {identity} {path}` (or name an existing key file in `{key}`)", default = if *configured { "" } else { " (the default)" })]
    NoKey {
        /// Configuration file.
        file: String,
        /// The configuration key of the path.
        key: &'static str,
        /// The path looked for.
        path: String,
        /// Whether the path was configured (rather than the default).
        configured: bool,
        /// The identity to suggest.
        identity: String,
    },
    /// The control thread panicked outside its tick's guard and ended; the
    /// daemon stopped with it.
    #[error("the control thread died (a panic outside its tick's guard): the arm was powered down and the partner told; see the log, and restart the daemon")]
    ControlDied,
    /// A command-line address that is not `HOST:PORT`.
    #[error("command line: `{option} {value}`: not HOST:PORT, for example 127.0.0.1:7700, [::1]:7700 or localhost:7700")]
    BadOption {
        /// The option.
        option: &'static str,
        /// Its value.
        value: String,
    },
    /// The follower has no pinned leader key.
    #[error("{file}: `follower_daemon.leader_public_key` is required with link.auth = \"keyed\": paste the public key that `teleop keygen --identity leader` printed on the leader's host (also in its .pub file)")]
    NoLeaderKey {
        /// Configuration file.
        file: String,
    },
    /// The leader allows no follower.
    #[error("{file}: no follower is allowed: add `[leader_daemon.followers]` with a line `NAME = \"x25519:…\"` per follower, its public key as `teleop keygen --identity NAME` printed it on the follower's host")]
    NoFollowers {
        /// Configuration file.
        file: String,
    },
    /// Puzzle-only mode on a non-loopback address without the explicit flag.
    #[error("{file}: link.auth = \"puzzle-only\" leaves the link unauthenticated and unencrypted, and {addr} (`{key}`) is not a loopback address; use auth = \"keyed\", or, on an isolated bench network only, also set link.allow_unauthenticated = true")]
    Unauthenticated {
        /// Configuration file.
        file: String,
        /// The configuration key of the address.
        key: &'static str,
        /// The address.
        addr: String,
    },
    /// The operator endpoint cannot be served as configured.
    #[error(transparent)]
    Endpoint(#[from] operator::EndpointError),
    /// A real-time step refused under `realtime.mode = "require"`.
    #[error(transparent)]
    Realtime(#[from] RealtimeError),
    /// The tokio runtime could not be built or set up.
    #[error(transparent)]
    Runtime(#[from] realtime::RuntimeError),
    /// Socket or thread error.
    #[error("{what}: {source}")]
    Io {
        /// What failed.
        what: String,
        /// Cause.
        source: std::io::Error,
    },
}

pub(super) fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> DaemonError {
    let what = what.into();
    move |source| DaemonError::Io { what, source }
}

/// An error and its causes on one line, each cause once: errors of this
/// workspace already put their cause into their message, and printing the
/// chain as well (as `anyhow` does) showed it twice.
pub fn report(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !out.contains(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
        cause = c.source();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        let e = DaemonError::Io {
            what: "listening on 127.0.0.1:7700".into(),
            source: std::io::Error::new(std::io::ErrorKind::AddrInUse, "address in use"),
        };
        assert_eq!(report(&e), "listening on 127.0.0.1:7700: address in use");
        let key = DaemonError::Key(KeyFileError::Io {
            path: "leader.key".into(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "not found"),
        });
        assert_eq!(report(&key), "leader.key: not found");
    }
}
