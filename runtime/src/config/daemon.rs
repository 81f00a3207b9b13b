//! `[link]`, `[leader_daemon]` and `[follower_daemon]`: the daemons' network,
//! operator endpoint and simulated backends.

use super::HardwareConfig;
use super::{Checker, ConfigError};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use teleop_protocol::keys::PublicKey;

/// Authentication mode of the link (see `protocol/PROTOCOL.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum AuthConfig {
    /// A Noise IK channel with a key pair per identity, then 000's identity
    /// and puzzle inside it; every frame encrypted and authenticated.
    #[default]
    Keyed,
    /// 000's identity and puzzle only, in the clear: both sides must set it,
    /// refused off loopback without `link.allow_unauthenticated`, warned at
    /// every start and shown in `/status`.
    PuzzleOnly,
}

/// How the session's state frames travel (`link.transport`; `PROTOCOL.md` §9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TransportConfig {
    /// Everything on the TCP connection: reliable and in order, so a lost
    /// packet delays every frame behind it.
    #[default]
    Tcp,
    /// The handshake and the session's control messages on TCP, the state
    /// frames in UDP datagrams on the same port: a lost state is lost, not
    /// waited for (what CSM and the wave-integral scheme expect).
    Udp,
}

impl TransportConfig {
    /// Its code in the session parameters ([`teleop_protocol::params::TRANSPORTS`]).
    pub fn code(self) -> u8 {
        match self {
            Self::Tcp => 0,
            Self::Udp => teleop_protocol::params::TRANSPORT_UDP,
        }
    }
}

/// The link between the daemons.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkConfig {
    /// `"keyed"` or `"puzzle-only"`.
    pub auth: AuthConfig,
    /// Let `"puzzle-only"` run on a non-loopback address (an isolated bench
    /// network only: nothing on the link is authenticated).
    pub allow_unauthenticated: bool,
    /// `"tcp"` or `"udp"`: how the state frames travel; both sides must agree.
    pub transport: TransportConfig,
    /// No valid frame for this long faults the session (ms), 5 ..= 10000.
    /// Absent: 50 ms with `realtime.scheduling = "fifo"`, 250 ms otherwise
    /// (see [`SimConfig::watchdog_ms`]).
    pub watchdog_ms: Option<f64>,
    /// The handshake must finish within this (ms), 100 ..= 60000.
    pub handshake_timeout_ms: f64,
    /// Consecutive rejected frames that close the session, 1 ..= 1000.
    pub max_rejected_streak: u32,
    /// Consecutive out-of-range states that close the session, 1 ..= 1000.
    pub max_invalid_streak: u32,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            auth: AuthConfig::Keyed,
            allow_unauthenticated: false,
            transport: TransportConfig::Tcp,
            watchdog_ms: None,
            handshake_timeout_ms: 2000.0,
            max_rejected_streak: 3,
            max_invalid_streak: 3,
        }
    }
}

/// What the follower does when the leader ends the session on purpose
/// (its operator's `/stop`, Ctrl-C or SIGTERM: a `Shutdown` notice).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum OnLeaderStop {
    /// Keep reconnecting with backoff, amplifiers off, until the leader is
    /// back (a lost link, without the notice, always reconnects).
    #[default]
    Reconnect,
    /// Stop the follower daemon too, as its own `/stop` would.
    Exit,
}

/// Whether `addr` is `HOST:PORT` with a port (1 ..= 65535) and a non-empty
/// host: an IP address (IPv6 in brackets) or a name, resolved when used.
pub fn is_host_port(addr: &str) -> bool {
    if addr.parse::<std::net::SocketAddr>().is_ok() {
        return true;
    }
    let Some((host, port)) = addr.rsplit_once(':') else {
        return false;
    };
    !host.is_empty()
        && !host.contains(':')
        && host
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'.' | b'_'))
        && port.parse::<u16>().is_ok_and(|p| p > 0)
}

/// The leader daemon.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeaderDaemonConfig {
    /// Hardware backend: `"sim"` (leader device and operator model in this
    /// process) or `"external"` (a driver process, `[leader_daemon.hardware]`).
    pub backend: String,
    /// The `external` backend's driver.
    pub hardware: HardwareConfig,
    /// Address the leader listens on for the follower.
    pub listen: String,
    /// Local operator endpoint (HTTP).
    pub operator: String,
    /// Bearer token file of the operator endpoint (written by `teleop keygen
    /// --operator FILE`, mode 0600). With it every `POST` needs
    /// `Authorization: Bearer <token>`, and so does `GET /status` unless
    /// `operator` is a loopback address. Required when it is not.
    pub operator_token_file: Option<std::path::PathBuf>,
    /// This host's private key file (`teleop keygen --identity leader FILE`,
    /// mode 0600), used with `link.auth = "keyed"`. Absent: `leader.key` in
    /// the working directory.
    pub private_key_file: Option<PathBuf>,
    /// Public keys (`x25519:…`) refused whoever presents them; the log then
    /// says "revoked" rather than "unknown". Deleting a follower's entry from
    /// `followers` refuses it too.
    pub revoked_keys: Vec<String>,
    /// The followers allowed to connect: identity = its public key, as
    /// `teleop keygen --identity NAME` printed it. In puzzle-only mode only
    /// the names count.
    pub followers: BTreeMap<String, String>,
    /// Scenario whose start pose and operator script the sim backend plays.
    pub scenario: String,
    /// The sim operator plays the script this many times faster than real time, 0.1 ..= 20.
    pub script_rate: f64,
    /// Script time (s) the sim operator starts from, 0 ..= the scenario's duration.
    pub script_start_s: f64,
    /// Handshakes that may run side by side, 1 ..= 1024, counting sockets
    /// that linger after a refusal; a connection beyond this evicts the least
    /// advanced one (a lingering socket, else an idle connection, else the one
    /// with the fewest handshake steps done), so idle connections cannot keep
    /// the follower out (`PROTOCOL.md` §3.7).
    pub max_pending_handshakes: u32,
    /// The same per source address (IPv4 address or IPv6 /64), 1 ..=
    /// `max_pending_handshakes`: one host cannot take every slot.
    pub max_pending_per_source: u32,
    /// Noise handshakes a source may start per second, 0.1 ..= 10000 (each
    /// costs five X25519 operations); a connection over the rate is closed
    /// before its Noise message is read. A follower retries at most every
    /// `follower_daemon.reconnect_min_ms`.
    pub handshake_rate_per_source: f64,
    /// ... and at once, 1 ..= 10000 (the token bucket's size).
    pub handshake_burst_per_source: u32,
}

impl Default for LeaderDaemonConfig {
    fn default() -> Self {
        Self {
            backend: "sim".into(),
            hardware: HardwareConfig::side("leader"),
            listen: "127.0.0.1:7700".into(),
            operator: "127.0.0.1:7701".into(),
            operator_token_file: None,
            private_key_file: None,
            revoked_keys: Vec::new(),
            followers: BTreeMap::new(),
            scenario: "ee-contact".into(),
            script_rate: 1.0,
            script_start_s: 0.0,
            max_pending_handshakes: 16,
            max_pending_per_source: 8,
            handshake_rate_per_source: 20.0,
            handshake_burst_per_source: 20,
        }
    }
}

/// The follower daemon.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FollowerDaemonConfig {
    /// Hardware backend: `"sim"` (hydraulic arm and environment in this
    /// process) or `"external"` (a driver process, `[follower_daemon.hardware]`).
    pub backend: String,
    /// The `external` backend's driver.
    pub hardware: HardwareConfig,
    /// Leader address to connect to.
    pub connect: String,
    /// Local operator endpoint (HTTP).
    pub operator: String,
    /// Bearer token file of the operator endpoint (written by `teleop keygen
    /// --operator FILE`, mode 0600). With it every `POST` needs
    /// `Authorization: Bearer <token>`, and so does `GET /status` unless
    /// `operator` is a loopback address. Required when it is not.
    pub operator_token_file: Option<std::path::PathBuf>,
    /// Identity presented to the leader.
    pub identity: String,
    /// This host's private key file (`teleop keygen --identity NAME FILE`,
    /// mode 0600), used with `link.auth = "keyed"`. Absent: `IDENTITY.key`
    /// (`follower-1.key` by default) in the working directory.
    pub private_key_file: Option<PathBuf>,
    /// The leader's public key (`x25519:…`, printed by `teleop keygen` on the
    /// leader's host), pinned: a leader without its private key is refused.
    /// Required for `link.auth = "keyed"`.
    pub leader_public_key: Option<String>,
    /// Scenario whose start pose and wall the sim backend uses.
    pub scenario: String,
    /// Script time (s) whose pose the sim arm starts at; absent: the same as
    /// `leader_daemon.script_start_s` (0 by default). Keep it equal to the leader's.
    pub script_start_s: Option<f64>,
    /// After the leader's shutdown notice: `"reconnect"` (keep retrying) or
    /// `"exit"` (stop this daemon too).
    pub on_leader_stop: OnLeaderStop,
    /// First reconnection delay after a loss (ms), doubled up to `reconnect_max_ms`.
    pub reconnect_min_ms: f64,
    /// Longest reconnection delay (ms).
    pub reconnect_max_ms: f64,
    /// Category-1 stop: on a link fault during teleoperation the follower holds
    /// its pose under control this long before the amplifiers go off (ms),
    /// 0 ..= 5000; 0 = category 0 (off at once). See `SAFETY.md`.
    pub controlled_stop_ms: f64,
}

impl Default for FollowerDaemonConfig {
    fn default() -> Self {
        Self {
            backend: "sim".into(),
            hardware: HardwareConfig::side("follower"),
            connect: "127.0.0.1:7700".into(),
            operator: "127.0.0.1:7702".into(),
            operator_token_file: None,
            identity: "follower-1".into(),
            private_key_file: None,
            leader_public_key: None,
            scenario: "ee-contact".into(),
            script_start_s: None,
            on_leader_stop: OnLeaderStop::Reconnect,
            reconnect_min_ms: 100.0,
            reconnect_max_ms: 2000.0,
            controlled_stop_ms: 300.0,
        }
    }
}

impl super::SimConfig {
    /// The private key file of `role`'s daemon: the configured one, or the
    /// default (`leader.key`, `IDENTITY.key`); with its configuration key.
    pub fn private_key_file(&self, leader: bool) -> (&'static str, PathBuf) {
        if leader {
            (
                "leader_daemon.private_key_file",
                self.leader_daemon
                    .private_key_file
                    .clone()
                    .unwrap_or_else(|| PathBuf::from("leader.key")),
            )
        } else {
            let fd = &self.follower_daemon;
            (
                "follower_daemon.private_key_file",
                fd.private_key_file
                    .clone()
                    .unwrap_or_else(|| PathBuf::from(format!("{}.key", fd.identity))),
            )
        }
    }

    /// The script time (s) whose pose the follower's sim arm starts at.
    pub fn follower_script_start_s(&self) -> f64 {
        self.follower_daemon
            .script_start_s
            .unwrap_or(self.leader_daemon.script_start_s)
    }

    /// Range-check `[link]`, `[leader_daemon]` and `[follower_daemon]`.
    pub(super) fn validate_daemons(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        let l = &self.link;
        if let Some(w) = l.watchdog_ms {
            c.range("link.watchdog_ms", w, 5.0, 10_000.0)?;
        }
        c.range(
            "link.handshake_timeout_ms",
            l.handshake_timeout_ms,
            100.0,
            60_000.0,
        )?;
        c.range(
            "link.max_rejected_streak",
            l.max_rejected_streak as f64,
            1.0,
            1000.0,
        )?;
        c.range(
            "link.max_invalid_streak",
            l.max_invalid_streak as f64,
            1.0,
            1000.0,
        )?;
        let (ld, fd) = (&self.leader_daemon, &self.follower_daemon);
        for (key, backend) in [
            ("leader_daemon.backend", &ld.backend),
            ("follower_daemon.backend", &fd.backend),
        ] {
            if backend != "sim" && backend != "external" {
                return Err(c.invalid(
                    key,
                    format!("unknown backend {backend:?}; choose \"sim\" or \"external\""),
                ));
            }
        }
        ld.hardware.check(c, "leader_daemon")?;
        fd.hardware.check(c, "follower_daemon")?;
        // Each daemon plays a scenario of its own system (`device`, `robot`);
        // the 6-DOF daemons check theirs at start (`sides::cartesian`), so a
        // configuration for `teleop sim --system crs-a465` needs no daemon keys.
        use super::System;
        for (key, name, system) in [
            (
                "leader_daemon.scenario",
                &ld.scenario,
                System::of_device(self.device),
            ),
            (
                "follower_daemon.scenario",
                &fd.scenario,
                System::of_robot(self.robot),
            ),
        ] {
            if system == System::Hydraulic3dof && crate::scenario::find(name).is_none() {
                return Err(c.invalid(key, format!("unknown scenario {name:?}")));
            }
        }
        for (key, addr) in [
            ("leader_daemon.listen", &ld.listen),
            ("leader_daemon.operator", &ld.operator),
            ("follower_daemon.connect", &fd.connect),
            ("follower_daemon.operator", &fd.operator),
        ] {
            if !is_host_port(addr) {
                return Err(c.invalid(
                    key,
                    format!("{addr:?} is not HOST:PORT, for example 127.0.0.1:7700, [::1]:7700 or localhost:7700"),
                ));
            }
        }
        let identity = |key: &str, name: &str| {
            if !teleop_protocol::message::valid_identity(name) {
                return Err(c.invalid(
                    key,
                    format!(
                        "{name:?} is not an identity: {}",
                        teleop_protocol::message::IDENTITY_RULE
                    ),
                ));
            }
            Ok(())
        };
        // `usable`: the key must be able to authenticate a peer (not for a
        // revoked key: refusing a weak one there would only stop a start).
        let public = |key: &str, text: &str, usable: bool| {
            let k = PublicKey::parse(text).ok_or_else(|| {
                c.invalid(
                    key,
                    format!("{text:?} is not a public key (`x25519:` and 64 hex digits, as printed by `teleop keygen --identity NAME FILE`: the first word of FILE.pub, without the identity after it)"),
                )
            })?;
            match k.weakness().filter(|_| usable) {
                Some(why) => Err(c.invalid(
                    key,
                    format!("{text:?} cannot be a peer's public key: {why}; copy the key `teleop keygen` printed for that host"),
                )),
                None => Ok(()),
            }
        };
        for (name, key) in &ld.followers {
            identity("leader_daemon.followers", name)?;
            if self.link.auth == AuthConfig::Keyed {
                public(&format!("leader_daemon.followers.{name}"), key, true)?;
            }
        }
        for (i, k) in ld.revoked_keys.iter().enumerate() {
            public(&format!("leader_daemon.revoked_keys[{i}]"), k, false)?;
        }
        identity("follower_daemon.identity", &fd.identity)?;
        if let Some(k) = &fd.leader_public_key {
            public("follower_daemon.leader_public_key", k, true)?;
        }
        c.range("leader_daemon.script_rate", ld.script_rate, 0.1, 20.0)?;
        let duration = crate::scenario::find(&ld.scenario).map_or(0.0, |s| s.duration);
        c.range(
            "leader_daemon.script_start_s",
            ld.script_start_s,
            0.0,
            duration,
        )?;
        if let Some(t) = fd.script_start_s {
            let duration = crate::scenario::find(&fd.scenario).map_or(0.0, |s| s.duration);
            c.range("follower_daemon.script_start_s", t, 0.0, duration)?;
        }
        c.range(
            "follower_daemon.reconnect_min_ms",
            fd.reconnect_min_ms,
            1.0,
            60_000.0,
        )?;
        c.range(
            "follower_daemon.reconnect_max_ms",
            fd.reconnect_max_ms,
            fd.reconnect_min_ms,
            600_000.0,
        )?;
        c.range(
            "leader_daemon.max_pending_handshakes",
            f64::from(self.leader_daemon.max_pending_handshakes),
            1.0,
            1024.0,
        )?;
        c.range(
            "leader_daemon.max_pending_per_source",
            f64::from(ld.max_pending_per_source),
            1.0,
            f64::from(ld.max_pending_handshakes),
        )?;
        c.range(
            "leader_daemon.handshake_rate_per_source",
            ld.handshake_rate_per_source,
            0.1,
            10_000.0,
        )?;
        c.range(
            "leader_daemon.handshake_burst_per_source",
            f64::from(ld.handshake_burst_per_source),
            1.0,
            10_000.0,
        )?;
        c.range(
            "follower_daemon.controlled_stop_ms",
            fd.controlled_stop_ms,
            0.0,
            5000.0,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests;
