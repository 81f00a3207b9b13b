//! The network side of a daemon (tokio), a thin driver around the sans-IO
//! [`Connection`](teleop_protocol::session::Connection): the leader's accept
//! loop (any number of handshakes side by side, one session at a time), the
//! follower's connect loop with backoff ([`serve`]), the per-connection
//! byte mover ([`wire`]) and the session loop ([`session`]).

use crate::bridge::{Inbound, Outbound, Signals};
use crate::stats::LinkStats;
use rtrb::{Consumer, Producer};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use teleop_protocol::message::{
    CartesianFollowerState, CartesianLeaderState, FollowerState, LeaderState, Message, Role,
};
use teleop_protocol::session::Event;
use teleop_protocol::{CloseCode, ProtocolError};
use tracing::warn;

mod admission;
mod datagram;
mod handshakes;
mod serve;
mod session;
mod wire;

pub use datagram::bind as bind_datagrams;
pub use handshakes::THREAD as HANDSHAKE_THREAD;
pub use serve::{connect, serve, Handshakes};

/// A state type that travels in session frames.
pub trait WireState: Copy + Send + 'static {
    /// The side that sends this state.
    const ROLE: Role;
    /// As a message.
    fn into_message(self) -> Message;
    /// From a received event.
    fn from_event(e: &Event) -> Option<Self>;
    /// Our own timestamp that the partner's state echoes, and how long the
    /// partner held it (µs), for the round trip.
    fn echo_us(&self) -> Option<(u64, u64)>;
    /// The sender's timestamp (µs).
    fn time_us(&self) -> u64;
    /// The timestamp of the partner's that this state echoes (µs).
    fn echoed(&self) -> u64;
    /// Stamp how long the echoed timestamp was held before sending (µs).
    fn set_echo_delay(&mut self, us: u32);
}

macro_rules! wire_state_times {
    () => {
        fn echo_us(&self) -> Option<(u64, u64)> {
            (self.echo_time_us > 0).then_some((self.echo_time_us, u64::from(self.echo_delay_us)))
        }
        fn time_us(&self) -> u64 {
            self.time_us
        }
        fn echoed(&self) -> u64 {
            self.echo_time_us
        }
        fn set_echo_delay(&mut self, us: u32) {
            self.echo_delay_us = us;
        }
    };
}

impl WireState for LeaderState {
    const ROLE: Role = Role::Leader;
    fn into_message(self) -> Message {
        Message::LeaderState(self)
    }
    fn from_event(e: &Event) -> Option<Self> {
        match e {
            Event::Leader(s) => Some(*s),
            _ => None,
        }
    }
    wire_state_times!();
}

impl WireState for FollowerState {
    const ROLE: Role = Role::Follower;
    fn into_message(self) -> Message {
        Message::FollowerState(self)
    }
    fn from_event(e: &Event) -> Option<Self> {
        match e {
            Event::Follower(s) => Some(*s),
            _ => None,
        }
    }
    wire_state_times!();
}

impl WireState for CartesianLeaderState {
    const ROLE: Role = Role::Leader;
    fn into_message(self) -> Message {
        Message::CartesianLeaderState(self)
    }
    fn from_event(e: &Event) -> Option<Self> {
        match e {
            Event::CartesianLeader(s) => Some(*s),
            _ => None,
        }
    }
    wire_state_times!();
}

impl WireState for CartesianFollowerState {
    const ROLE: Role = Role::Follower;
    fn into_message(self) -> Message {
        Message::CartesianFollowerState(self)
    }
    fn from_event(e: &Event) -> Option<Self> {
        match e {
            Event::CartesianFollower(s) => Some(*s),
            _ => None,
        }
    }
    wire_state_times!();
}

/// The network's ends of the exchange with the control thread.
pub struct NetPorts<L, R> {
    /// To the control thread.
    pub inbound: Producer<Inbound<R>>,
    /// From the control thread.
    pub outbound: Consumer<Outbound<L>>,
    /// Flags shared with the control thread that cannot be dropped.
    pub signals: Arc<Signals>,
    /// The control thread's wake-ups (one datagram per state it pushed).
    pub wake: std::os::unix::net::UnixDatagram,
}

/// Shared link statistics (read by the operator endpoint; never touched by the control thread).
pub type SharedLinkStats = Arc<Mutex<LinkStats>>;

/// Frames the session may queue for the writer task before it gives up on a
/// peer that does not read: 64 frames are 64 ms of state at 1 kHz.
const SEND_QUEUE: usize = 64;

/// Ring slots kept free for the control events (link up/down, partner
/// switch-off and shutdown): states are not pushed into the last ones.
const RESERVED_SLOTS: usize = 8;

/// Timer for the watchdog and the handshake deadline; sending is driven by
/// the control thread's wake-ups, not by this.
const TIMER: Duration = Duration::from_millis(2);

fn now_us(epoch: std::time::Instant) -> u64 {
    epoch.elapsed().as_micros() as u64
}

fn lock(stats: &SharedLinkStats) -> std::sync::MutexGuard<'_, LinkStats> {
    stats.lock().unwrap_or_else(|p| p.into_inner())
}

/// How a session ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// The connection failed or was closed; the cause is reported to the control thread.
    Lost,
    /// We stopped gracefully.
    Stopped,
    /// The partner announced its stop (`Shutdown`), then closed.
    PartnerStopped,
    /// The leader turned this follower away (`Close{Busy}`): another
    /// follower's session is live.
    Busy,
}

/// What the follower does when the leader stops on purpose
/// (`follower_daemon.on_leader_stop`).
#[derive(Debug, Clone)]
pub struct OnPartnerStop {
    /// Reconnect, or stop this daemon too.
    pub mode: crate::config::OnLeaderStop,
    /// The daemon's stop signal (also what the connect loop watches).
    pub stop: tokio::sync::watch::Sender<bool>,
}

/// The network task's side of the exchange, with the wake-up socket in tokio.
struct Net<L, R> {
    ports: NetPorts<L, R>,
    wake: tokio::net::UnixDatagram,
    /// The leader's datagram socket (`link.transport = "udp"`), drained
    /// with the rings while no session reads it.
    udp: Option<Arc<tokio::net::UdpSocket>>,
}

impl<L, R> Net<L, R> {
    fn new(ports: NetPorts<L, R>) -> std::io::Result<Self> {
        let wake = tokio::net::UnixDatagram::from_std(ports.wake.try_clone()?)?;
        Ok(Self {
            ports,
            wake,
            udp: None,
        })
    }

    /// A control event: never dropped silently. The reserve keeps room for it;
    /// if even that is gone the control thread has stopped draining, which
    /// its own staleness watchdog and the link-lost flag cover.
    fn event(&mut self, e: Inbound<R>) {
        if self.ports.inbound.push(e).is_err() {
            warn!(
                event = "link",
                "control ring full: event not delivered; the control thread's watchdog covers it"
            );
        }
    }

    /// Discard what the control thread sent while there is no session.
    fn drain(&mut self) {
        while self.ports.outbound.pop().is_ok() {}
        let mut b = [0u8; 64];
        while self.wake.try_recv(&mut b).is_ok() {}
        if let Some(u) = &self.udp {
            while u.try_recv_from(&mut b).is_ok() {}
        }
    }
}

/// A close code as a sentence and a hint of what to check, as the side
/// `role` sees it (`by_peer`: the partner sent the code, rather than we).
pub fn explain(code: CloseCode, by_peer: bool, role: Role) -> String {
    let follower = role == Role::Follower;
    let hint = match code {
        CloseCode::Normal => "an operator stopped a daemon",
        CloseCode::VersionMismatch => "install the same teleop version on both hosts",
        CloseCode::ConfigMismatch => {
            "compare the [link] sections and the shared keys of both configurations; the line before names the key that differs, if a session parameter"
        }
        CloseCode::Refused if follower => {
            "the leader's [leader_daemon.followers] must list follower_daemon.identity with this host's public key (its .pub file); the leader's log says which check failed"
        }
        CloseCode::Refused => "the line before says which check failed",
        CloseCode::HandshakeFailed if follower => {
            "the leader does not hold the private key of follower_daemon.leader_public_key: compare it with leader.key.pub on the leader's host; or a Hello was altered in transit"
        }
        CloseCode::HandshakeFailed => {
            "the follower pins another leader key: its follower_daemon.leader_public_key must be this host's public key; or a Hello was altered in transit"
        }
        CloseCode::ProtocolViolation if by_peer => {
            "check that both hosts run the same teleop version and that the address is the partner's link port, not another service"
        }
        CloseCode::ProtocolViolation => {
            "the partner sent what the protocol does not allow at this step, or took longer than link.handshake_timeout_ms"
        }
        CloseCode::TooManyRejected => {
            "frames were altered or injected in transit (link.max_rejected_streak)"
        }
        CloseCode::Watchdog => {
            "the network or the partner stalled; on a loaded host raise link.watchdog_ms on both sides"
        }
        CloseCode::InvalidData => {
            "a sensor is wrong, the two sides' ranges differ, or the closing side moved outside the session's range (link.max_invalid_streak); the closing side's log and /status name the variable"
        }
        CloseCode::ControlFailure => "the log and /status of the side that failed say why",
        CloseCode::Busy if follower => {
            "stop or switch off the follower that holds the session; this one keeps retrying"
        }
        CloseCode::Busy => "an authenticated follower was turned away while a session is live",
    };
    format!("{}: {hint}", code.meaning())
}

/// A length prefix that reads as text means the peer does not speak this
/// protocol at all (an HTTP server answers a Hello with `HTTP/1.1 400`, whose
/// first four bytes read as a length of 1347703880): say so, and name the
/// likely mistake, as the side `role` sees it.
pub fn not_teleop(err: &ProtocolError, role: Role) -> Option<String> {
    let ProtocolError::FrameTooLarge { len, .. } = err else {
        return None;
    };
    let bytes = len.to_le_bytes();
    if !bytes.iter().all(|b| b.is_ascii_graphic() || *b == b' ') {
        return None;
    }
    let text = String::from_utf8_lossy(&bytes).into_owned();
    let (partner, hint) = match role {
        Role::Follower if text.starts_with("HTTP") => (
            "leader",
            "an HTTP server answered: follower_daemon.connect (or --connect) probably names the leader's operator endpoint (leader_daemon.operator, port 7701 by default) instead of its link port (leader_daemon.listen, port 7700 by default)",
        ),
        Role::Follower => (
            "leader",
            "another service listens there: check the port of follower_daemon.connect (or --connect) against leader_daemon.listen",
        ),
        Role::Leader if ["GET ", "POST", "HEAD", "PUT ", "OPTI"].contains(&text.as_str()) => (
            "follower",
            "an HTTP client (a browser, curl) connected to the link port; the operator endpoint is leader_daemon.operator",
        ),
        Role::Leader => ("follower", "something other than a teleop follower connected to the link port"),
    };
    Some(format!(
        "the peer is not a teleop {partner}: its first bytes are the text {text:?}, not a frame; {hint}"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_where_a_frame_length_belongs_is_recognised() {
        let http = ProtocolError::FrameTooLarge {
            len: u32::from_le_bytes(*b"HTTP"),
            max: 512,
        };
        assert_eq!(u32::from_le_bytes(*b"HTTP"), 1_347_703_880);
        let m = not_teleop(&http, Role::Follower).unwrap();
        assert!(
            m.contains("not a teleop leader") && m.contains("operator endpoint"),
            "{m}"
        );
        let get = ProtocolError::FrameTooLarge {
            len: u32::from_le_bytes(*b"GET "),
            max: 512,
        };
        assert!(not_teleop(&get, Role::Leader)
            .unwrap()
            .contains("HTTP client"));
        let binary = ProtocolError::FrameTooLarge {
            len: 0xFFFF_FFFF,
            max: 512,
        };
        assert_eq!(not_teleop(&binary, Role::Follower), None);
        assert_eq!(not_teleop(&ProtocolError::BadMac, Role::Follower), None);
    }

    #[test]
    fn every_close_code_has_a_sentence_and_a_hint() {
        for code in CloseCode::ALL {
            for role in [Role::Leader, Role::Follower] {
                let t = explain(code, true, role);
                assert!(
                    t.contains(code.meaning()) && t.len() > code.meaning().len() + 10,
                    "{t}"
                );
            }
        }
    }
}
