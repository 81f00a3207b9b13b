//! One connection's state machine: the handshake ([`crate::session`]'s
//! `handshake` module: Hello, Noise IK, then 000 §4.1's identity and puzzle
//! and the parameter exchange inside the channel), then the authorised
//! session with its watchdog.
//!
//! Driven by the caller: [`Connection::handle_bytes`] with what the socket
//! delivered, [`Connection::handle_timeout`] with the current time, and
//! [`Connection::poll_transmit`] / [`Connection::poll_event`] for what to write
//! and what happened. Times are microseconds of the caller's monotonic clock.

use crate::auth::{Followers, Refusal};
use crate::channel::Channel;
use crate::error::{CloseCode, ProtocolError};
use crate::frame::{self, FrameDecoder};
use crate::keys::{PrivateKey, PublicKey};
use crate::message::{
    AuthMode, CartesianFollowerState, CartesianLeaderState, FollowerState, GainVerdict, Gains,
    LeaderState, Message, Role,
};
use crate::params::{Mismatch, SessionParameters};
use crate::validity::{Limits, Violation};
use std::collections::VecDeque;

mod datagram;
mod handshake;
mod receive;

/// Connection settings.
#[derive(Debug, Clone)]
pub struct Config {
    /// Our role.
    pub role: Role,
    /// Authentication mode; both sides must use the same.
    pub auth: AuthMode,
    /// Our static key (required for [`AuthMode::Keyed`]).
    pub static_key: Option<PrivateKey>,
    /// Follower: the leader's public key, pinned (required for
    /// [`AuthMode::Keyed`]). Leader: unused.
    pub leader_key: Option<PublicKey>,
    /// Follower: our identity. Leader: unused.
    pub identity: String,
    /// Leader: who may connect. Follower: unused.
    pub followers: Followers,
    /// No valid frame for this long faults the session (µs).
    pub watchdog_us: u64,
    /// The handshake must finish within this (µs).
    pub handshake_timeout_us: u64,
    /// Consecutive rejected frames (bad tag, replay, undecodable) that close the session.
    pub max_rejected_streak: u32,
    /// Consecutive out-of-range states that close the session: received
    /// ones, and this side's own that [`Connection::send`] refused.
    pub max_invalid_streak: u32,
    /// Ranges of the exchanged variables.
    pub limits: Limits,
    /// What the peer must share with us (checked in the handshake).
    pub parameters: SessionParameters,
}

/// Something the caller must act on.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// The handshake succeeded; session frames flow from now on.
    Authorised {
        /// The follower's identity.
        peer: String,
    },
    /// A valid leader state arrived (follower side).
    Leader(LeaderState),
    /// A valid follower state arrived (leader side).
    Follower(FollowerState),
    /// A valid 6-DOF leader state arrived (follower side, system 1).
    CartesianLeader(CartesianLeaderState),
    /// A valid 6-DOF follower state arrived (leader side, system 1).
    CartesianFollower(CartesianFollowerState),
    /// The peer's operator switched off.
    PartnerSwitchOff,
    /// The peer announced a graceful stop.
    PartnerShutdown(CloseCode),
    /// Follower: the leader proposes a change of the gains (`PROTOCOL.md` §10).
    GainProposal {
        /// The proposal's number.
        id: u32,
        /// Ramp duration (ms).
        ramp_ms: u32,
        /// The leader's values now.
        from: Gains,
        /// The values asked for.
        to: Gains,
    },
    /// Leader: the follower's answer to proposal `id`.
    GainAnswer {
        /// The proposal's number.
        id: u32,
        /// Accepted, or why not.
        verdict: GainVerdict,
    },
    /// Follower: the leader starts the accepted change `id` at its clock
    /// time `start_us`.
    GainStart {
        /// The proposal's number.
        id: u32,
        /// Start on the leader's clock (µs).
        start_us: u64,
    },
    /// A frame was rejected (counted); the session continues unless the streak is too long.
    Rejected(ProtocolError),
    /// A received variable was out of range and not used.
    InvalidData(Violation),
    /// The peer's session parameters differ from ours; the connection closes
    /// with `ConfigMismatch`.
    ParameterMismatch(Mismatch),
    /// Leader: why the follower was refused (the wire only says `Refused`).
    Refused(Refusal),
    /// The connection is finished: flush the transmit queue and close the socket.
    Closed {
        /// Why.
        code: CloseCode,
        /// Whether the peer closed it (`Close` received) or we did.
        by_peer: bool,
    },
}

/// Link counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// Frames queued for sending.
    pub sent: u64,
    /// Frames received and accepted.
    pub received: u64,
    /// Frames rejected (bad tag, replay, undecodable).
    pub rejected: u64,
    /// Received states with out-of-range variables.
    pub invalid: u64,
    /// Datagrams refused as already received (duplicated by the network, or
    /// replayed): not used, not in the rejection streak.
    pub duplicates: u64,
    /// Datagrams refused as older than the replay window: not used, not in
    /// the rejection streak.
    pub too_old: u64,
    /// Datagrams accepted below the newest one (reordered in transit).
    pub reordered: u64,
    /// Datagram nonces skipped by the newest accepted (lost, or reordered
    /// and still to come).
    pub skipped: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    AwaitHello,
    /// Leader: the follower's Noise message; follower: the leader's.
    AwaitNoise,
    AwaitIdentityRequest,
    AwaitIdentity,
    AwaitPuzzle,
    AwaitPuzzleAnswer,
    AwaitParameters,
    AwaitAuthorised,
    Session,
    Closed,
}

impl State {
    fn name(self) -> &'static str {
        match self {
            State::AwaitHello => "await-hello",
            State::AwaitNoise => "await-noise",
            State::AwaitIdentityRequest => "await-identity-request",
            State::AwaitIdentity => "await-identity",
            State::AwaitPuzzle => "await-puzzle",
            State::AwaitPuzzleAnswer => "await-puzzle-answer",
            State::AwaitParameters => "await-parameters",
            State::AwaitAuthorised => "await-authorised",
            State::Session => "session",
            State::Closed => "closed",
        }
    }
}

/// One connection, either side.
pub struct Connection {
    cfg: Config,
    state: State,
    decoder: FrameDecoder,
    transmit: VecDeque<Vec<u8>>,
    /// Sealed datagrams to send (UDP sessions, `PROTOCOL.md` §9).
    datagrams: VecDeque<Vec<u8>>,
    events: VecDeque<Event>,
    /// Fresh random bytes: the Noise ephemeral private key.
    ephemeral: [u8; 32],
    puzzle: u64,
    /// The payload of the Hello we sent (for the prologue).
    hello: Vec<u8>,
    noise: Option<snow::HandshakeState>,
    channel: Option<Channel>,
    peer_identity: String,
    peer_key: Option<PublicKey>,
    started_us: u64,
    last_valid_us: u64,
    rejected_streak: u32,
    invalid_streak: u32,
    /// This side's own states refused by [`Connection::send`], in a row.
    unsent_streak: u32,
    counters: Counters,
    /// Leader: another session is live, so a follower that completes the
    /// handshake gets `Close{Busy}` in place of `Authorised` (§3.7).
    busy: bool,
}

impl core::fmt::Debug for Connection {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Connection")
            .field("role", &self.cfg.role)
            .field("state", &self.state)
            .field("channel", &self.channel)
            .field("counters", &self.counters)
            .finish_non_exhaustive()
    }
}

impl Connection {
    /// The follower's side of a new TCP connection. `ephemeral` must be
    /// fresh random bytes (the Noise ephemeral key). Queues our `Hello`.
    pub fn client(cfg: Config, ephemeral: [u8; 32], now_us: u64) -> Self {
        let mut c = Self::new(cfg, ephemeral, 0, now_us);
        c.send_hello();
        c
    }

    /// The leader's side of an accepted TCP connection. `ephemeral` and
    /// `puzzle` must be fresh random values. The challenge sent is `puzzle`
    /// with bit 63 set, so the `Puzzle` frame always has the same length.
    pub fn server(cfg: Config, ephemeral: [u8; 32], puzzle: u64, now_us: u64) -> Self {
        Self::new(cfg, ephemeral, puzzle | 1 << 63, now_us)
    }

    fn new(cfg: Config, ephemeral: [u8; 32], puzzle: u64, now_us: u64) -> Self {
        Self {
            cfg,
            state: State::AwaitHello,
            decoder: FrameDecoder::new(),
            transmit: VecDeque::new(),
            datagrams: VecDeque::new(),
            events: VecDeque::new(),
            ephemeral,
            puzzle,
            hello: Vec::new(),
            noise: None,
            channel: None,
            peer_identity: String::new(),
            peer_key: None,
            started_us: now_us,
            last_valid_us: now_us,
            rejected_streak: 0,
            invalid_streak: 0,
            unsent_streak: 0,
            counters: Counters::default(),
            busy: false,
        }
    }

    /// Whether the session is authorised.
    pub fn is_authorised(&self) -> bool {
        self.state == State::Session
    }

    /// Whether the connection is finished.
    pub fn is_closed(&self) -> bool {
        self.state == State::Closed
    }

    /// Handshake messages received and accepted so far: 0 before the peer's
    /// Hello (and once closed), then one more per step of `PROTOCOL.md` §3
    /// (Hello, Noise message, identity or its request, puzzle or its answer,
    /// parameters, `Authorised`). The leader evicts the least advanced
    /// pending handshake first (§3.7): an idle socket is at 0, an honest
    /// follower that has sent its Noise message at 2 or more.
    pub fn handshake_step(&self) -> u8 {
        match self.state {
            State::AwaitHello | State::Closed => 0,
            State::AwaitNoise => 1,
            State::AwaitIdentityRequest | State::AwaitIdentity => 2,
            State::AwaitPuzzle | State::AwaitPuzzleAnswer => 3,
            State::AwaitParameters => 4,
            State::AwaitAuthorised => 5,
            State::Session => 6,
        }
    }

    /// Leader: whether another session is live now. If it is when the
    /// follower's `Parameters` have been checked, the leader sends a sealed
    /// `Close{Busy}` in place of `Authorised` (`PROTOCOL.md` §3.7), so the
    /// follower never starts sending states towards the live session.
    pub fn set_busy(&mut self, busy: bool) {
        self.busy = busy;
    }

    /// Leader, keyed mode: the next frame is the follower's Noise message 1,
    /// whose processing costs five X25519 operations. The daemon charges its
    /// per-address handshake rate here, before it hands the frame over.
    pub fn awaits_noise_message(&self) -> bool {
        self.cfg.role == Role::Leader && self.state == State::AwaitNoise
    }

    /// Whether frames are encrypted (a Noise channel is up).
    pub fn is_encrypted(&self) -> bool {
        self.channel.as_ref().is_some_and(Channel::is_encrypted)
    }

    /// Leader: the static key the follower proved in the handshake.
    pub fn peer_key(&self) -> Option<PublicKey> {
        self.peer_key
    }

    /// The configuration this connection runs on.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Link counters.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Bytes the frame decoder holds (bounded by `2 ×` [`frame::MAX_FRAME`]).
    pub fn buffered(&self) -> usize {
        self.decoder.buffered()
    }

    /// The next bytes to write to the socket.
    pub fn poll_transmit(&mut self) -> Option<Vec<u8>> {
        self.transmit.pop_front()
    }

    /// The next event.
    pub fn poll_event(&mut self) -> Option<Event> {
        self.events.pop_front()
    }

    fn send_clear(&mut self, msg: &Message) {
        let mut buf = [0u8; frame::MAX_PAYLOAD];
        if let Ok(body) = msg.encode(&mut buf) {
            self.transmit.push_back(frame::encode(body));
            self.counters.sent += 1;
        }
    }

    fn send_sealed(&mut self, msg: &Message) {
        if let Some(c) = self.channel.as_mut() {
            match c.seal(msg) {
                Ok(p) => {
                    self.transmit.push_back(frame::encode(&p));
                    self.counters.sent += 1;
                }
                // Nothing more can be sealed, not even a Close: end here.
                Err(ProtocolError::SequenceExhausted) if self.state != State::Closed => {
                    self.state = State::Closed;
                    self.events.push_back(Event::Closed {
                        code: CloseCode::ProtocolViolation,
                        by_peer: false,
                    });
                }
                Err(_) => {}
            }
        }
    }

    /// Close with `code`: a `Close` (sealed once the channel is up, in the
    /// clear before) is queued, and [`Event::Closed`] raised.
    pub fn close(&mut self, code: CloseCode) {
        if self.state == State::Closed {
            return;
        }
        let m = Message::Close { code };
        if self.channel.is_some() {
            self.send_sealed(&m);
        } else {
            self.send_clear(&m);
        }
        self.state = State::Closed;
        self.events.push_back(Event::Closed {
            code,
            by_peer: false,
        });
    }

    fn peer_closed(&mut self, code: CloseCode) {
        if self.state != State::Closed {
            self.state = State::Closed;
            self.events.push_back(Event::Closed {
                code,
                by_peer: true,
            });
        }
    }

    /// Send a session message (`LeaderState`, `FollowerState`, `SwitchOff`,
    /// `Shutdown`, and the gain exchange of `PROTOCOL.md` §10 in its
    /// direction: `GainProposal` and `GainStart` from the leader,
    /// `GainAnswer` from the follower). State messages are range-checked
    /// first and never sent when invalid; `max_invalid_streak` refused in
    /// a row close the session with `InvalidData` (`PROTOCOL.md` §5), as
    /// that many received would.
    ///
    /// # Errors
    /// The violation, for a state out of range; [`SendError::NotAuthorised`]
    /// outside an authorised session.
    pub fn send(&mut self, msg: &Message) -> Result<(), SendError> {
        if self.state != State::Session {
            return Err(SendError::NotAuthorised);
        }
        let l = &self.cfg.limits;
        let checked = match msg {
            Message::LeaderState(s) => Some(l.check_leader(s)),
            Message::FollowerState(s) => Some(l.check_follower(s)),
            Message::CartesianLeaderState(s) => Some(l.check_cartesian_leader(s)),
            Message::CartesianFollowerState(s) => Some(l.check_cartesian_follower(s)),
            _ => None,
        };
        match checked {
            Some(Err(v)) => {
                self.unsent_streak += 1;
                if self.unsent_streak >= self.cfg.max_invalid_streak {
                    self.close(CloseCode::InvalidData);
                }
                return Err(SendError::Invalid(v));
            }
            Some(Ok(())) => self.unsent_streak = 0,
            None => {}
        }
        match msg {
            Message::LeaderState(_)
            | Message::FollowerState(_)
            | Message::CartesianLeaderState(_)
            | Message::CartesianFollowerState(_)
            | Message::SwitchOff
            | Message::Shutdown { .. } => {}
            Message::GainProposal { .. } | Message::GainStart { .. }
                if self.cfg.role == Role::Leader => {}
            Message::GainAnswer { .. } if self.cfg.role == Role::Follower => {}
            _ => return Err(SendError::NotAuthorised),
        }
        if self.is_datagram() && datagram::is_state(msg) {
            self.send_datagram(msg);
        } else {
            self.send_sealed(msg);
        }
        Ok(())
    }

    /// Send any message through the channel without the range check, as a
    /// faulty or hostile peer would. Only with the `test-peer` feature.
    #[cfg(feature = "test-peer")]
    pub fn send_unchecked(&mut self, msg: &Message) {
        self.send_sealed(msg);
    }

    /// Seal arbitrary plaintext bytes with the next sequence number, as a
    /// hostile peer that holds the session keys would. Only with the
    /// `test-peer` feature (the fuzzing harness uses it).
    #[cfg(feature = "test-peer")]
    pub fn send_raw_sealed(&mut self, plaintext: &[u8]) {
        if let (Some(c), true) = (self.channel.as_mut(), plaintext.len() <= 400) {
            self.transmit
                .push_back(frame::encode(&c.seal_raw(plaintext)));
        }
    }

    /// Check timers: the handshake deadline before authorisation, the watchdog after.
    pub fn handle_timeout(&mut self, now_us: u64) {
        match self.state {
            State::Closed => {}
            State::Session => {
                if now_us.saturating_sub(self.last_valid_us) > self.cfg.watchdog_us {
                    self.close(CloseCode::Watchdog);
                }
            }
            _ => {
                if now_us.saturating_sub(self.started_us) > self.cfg.handshake_timeout_us {
                    self.close(CloseCode::ProtocolViolation);
                }
            }
        }
    }
}

/// Why [`Connection::send`] refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SendError {
    /// A variable is out of range: not sent.
    #[error("not sent: {0}")]
    Invalid(Violation),
    /// Only session messages, and only in an authorised session.
    #[error("not an authorised session")]
    NotAuthorised,
}
