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
    /// Keyed authentication without this side's private key file.
    #[error("{file}: `{key}` is required with link.auth = \"keyed\": create a key pair on this host with `teleop keygen --identity {identity} {identity}.key` and name the file there")]
    NoKey {
        /// Configuration file.
        file: String,
        /// The missing key.
        key: &'static str,
        /// The identity to suggest.
        identity: String,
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
