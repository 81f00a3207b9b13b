//! One connection's state machine: handshake (000 §4.1 plus keyed
//! authentication), then the authenticated session with its watchdog.
//!
//! Driven by the caller: [`Connection::handle_bytes`] with what the socket
//! delivered, [`Connection::handle_timeout`] with the current time, and
//! [`Connection::poll_transmit`] / [`Connection::poll_event`] for what to write
//! and what happened. Times are microseconds of the caller's monotonic clock.

use crate::auth::{self, Opener, Sealer};
use crate::error::{CloseCode, ProtocolError};
use crate::frame::{self, FrameDecoder};
use crate::message::{AuthMode, FollowerState, LeaderState, Message, Role};
use crate::params::{Mismatch, SessionParameters};
use crate::validity::{Limits, Violation};
use crate::PROTOCOL_VERSION;
use std::collections::VecDeque;

/// Connection settings.
#[derive(Debug, Clone)]
pub struct Config {
    /// Our role.
    pub role: Role,
    /// Authentication mode; both sides must use the same.
    pub auth: AuthMode,
    /// Pre-shared key (required for [`AuthMode::Keyed`]).
    pub key: Option<[u8; 32]>,
    /// Follower: our identity. Leader: unused.
    pub identity: String,
    /// Leader: identities allowed to connect. Follower: unused.
    pub allowed_identities: Vec<String>,
    /// No valid frame for this long faults the session (µs).
    pub watchdog_us: u64,
    /// The handshake must finish within this (µs).
    pub handshake_timeout_us: u64,
    /// Consecutive rejected frames (bad MAC, replay, undecodable) that close the session.
    pub max_rejected_streak: u32,
    /// Consecutive out-of-range states that close the session.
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
    /// The peer's operator switched off.
    PartnerSwitchOff,
    /// The peer announced a graceful stop.
    PartnerShutdown(CloseCode),
    /// A frame was rejected (counted); the session continues unless the streak is too long.
    Rejected(ProtocolError),
    /// A received variable was out of range and not used.
    InvalidData(Violation),
    /// The peer's session parameters differ from ours; the connection closes
    /// with `ConfigMismatch`.
    ParameterMismatch(Mismatch),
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
    /// Frames rejected (bad MAC, replay, undecodable).
    pub rejected: u64,
    /// Received states with out-of-range variables.
    pub invalid: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    AwaitHello,
    AwaitIdentityRequest,
    AwaitIdentity,
    AwaitPuzzle,
    AwaitPuzzleAnswer,
    AwaitKeyChallenge,
    AwaitKeyResponse,
    AwaitKeyConfirm,
    AwaitParameters,
    AwaitAuthorised,
    Session,
    Closed,
}

impl State {
    fn name(self) -> &'static str {
        match self {
            State::AwaitHello => "await-hello",
            State::AwaitIdentityRequest => "await-identity-request",
            State::AwaitIdentity => "await-identity",
            State::AwaitPuzzle => "await-puzzle",
            State::AwaitPuzzleAnswer => "await-puzzle-answer",
            State::AwaitKeyChallenge => "await-key-challenge",
            State::AwaitKeyResponse => "await-key-response",
            State::AwaitKeyConfirm => "await-key-confirm",
            State::AwaitParameters => "await-parameters",
            State::AwaitAuthorised => "await-authorised",
            State::Session => "session",
            State::Closed => "closed",
        }
    }
}

/// One connection, either side.
#[derive(Debug)]
pub struct Connection {
    cfg: Config,
    state: State,
    decoder: FrameDecoder,
    transmit: VecDeque<Vec<u8>>,
    events: VecDeque<Event>,
    nonce: [u8; 32],
    peer_nonce: [u8; 32],
    puzzle: u64,
    peer_identity: String,
    sealer: Option<Sealer>,
    opener: Option<Opener>,
    started_us: u64,
    last_valid_us: u64,
    rejected_streak: u32,
    invalid_streak: u32,
    counters: Counters,
}

impl Connection {
    /// The follower's side of a new TCP connection. `nonce` must be fresh
    /// random bytes. Queues our `Hello` (the version goes first).
    pub fn client(cfg: Config, nonce: [u8; 32], now_us: u64) -> Self {
        let mut c = Self::new(cfg, nonce, 0, now_us);
        c.send_clear(&c.hello());
        c
    }

    /// The leader's side of an accepted TCP connection. `nonce` and `puzzle`
    /// must be fresh random values.
    pub fn server(cfg: Config, nonce: [u8; 32], puzzle: u64, now_us: u64) -> Self {
        Self::new(cfg, nonce, puzzle, now_us)
    }

    fn new(cfg: Config, nonce: [u8; 32], puzzle: u64, now_us: u64) -> Self {
        Self {
            cfg,
            state: State::AwaitHello,
            decoder: FrameDecoder::new(),
            transmit: VecDeque::new(),
            events: VecDeque::new(),
            nonce,
            peer_nonce: [0; 32],
            puzzle,
            peer_identity: String::new(),
            sealer: None,
            opener: None,
            started_us: now_us,
            last_valid_us: now_us,
            rejected_streak: 0,
            invalid_streak: 0,
            counters: Counters::default(),
        }
    }

    fn hello(&self) -> Message {
        Message::Hello {
            version: PROTOCOL_VERSION,
            role: self.cfg.role,
            auth: self.cfg.auth,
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

    /// Link counters.
    pub fn counters(&self) -> Counters {
        self.counters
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
        if let Some(s) = self.sealer.as_mut() {
            if let Ok(p) = s.seal(msg) {
                self.transmit.push_back(frame::encode(&p));
                self.counters.sent += 1;
            }
        }
    }

    /// Close with `code`: the peer is told (sealed if the session is keyed),
    /// and [`Event::Closed`] is raised. Idempotent.
    pub fn close(&mut self, code: CloseCode) {
        if self.state == State::Closed {
            return;
        }
        let msg = Message::Close { code };
        if self.sealer.is_some() {
            self.send_sealed(&msg);
        } else {
            self.send_clear(&msg);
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
    /// `Shutdown`). State messages are range-checked first and never sent when
    /// invalid.
    ///
    /// # Errors
    /// The violation, for a state out of range; [`ProtocolError::Unexpected`]
    /// outside an authorised session.
    pub fn send(&mut self, msg: &Message) -> Result<(), SendError> {
        if self.state != State::Session {
            return Err(SendError::NotAuthorised);
        }
        match msg {
            Message::LeaderState(s) => self
                .cfg
                .limits
                .check_leader(s)
                .map_err(SendError::Invalid)?,
            Message::FollowerState(s) => self
                .cfg
                .limits
                .check_follower(s)
                .map_err(SendError::Invalid)?,
            Message::SwitchOff | Message::Shutdown { .. } => {}
            _ => return Err(SendError::NotAuthorised),
        }
        self.send_sealed(msg);
        Ok(())
    }

    /// Send any session message without the range check, as a faulty or
    /// hostile peer would. Only with the `test-peer` feature, for tests.
    #[cfg(feature = "test-peer")]
    pub fn send_unchecked(&mut self, msg: &Message) {
        self.send_sealed(msg);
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

    /// Feed bytes read from the socket.
    pub fn handle_bytes(&mut self, bytes: &[u8], now_us: u64) {
        if self.state == State::Closed {
            return;
        }
        self.decoder.push(bytes);
        loop {
            match self.decoder.next_payload() {
                Ok(Some(p)) => self.handle_payload(&p, now_us),
                Ok(None) => break,
                Err(e) => {
                    // Framing cannot be resynchronised: close.
                    self.counters.rejected += 1;
                    self.events.push_back(Event::Rejected(e));
                    self.close(CloseCode::ProtocolViolation);
                }
            }
            if self.state == State::Closed {
                break;
            }
        }
    }

    fn handle_payload(&mut self, payload: &[u8], now_us: u64) {
        if let Some(opener) = self.opener.as_mut() {
            match opener.open(payload) {
                Ok(m) => {
                    self.counters.received += 1;
                    // Only a frame that is accepted and used feeds the
                    // watchdog and clears the rejection streak: a peer that
                    // sends well-tagged frames of the wrong kind must not keep
                    // the session alive.
                    let rejected = self.counters.rejected;
                    if self.handle_message(m) {
                        self.rejected_streak = 0;
                        self.last_valid_us = now_us;
                    } else if self.state == State::Session && self.counters.rejected > rejected {
                        // A well-sealed frame of a kind not allowed here. (An
                        // out-of-range state counts in the invalid streak.)
                        self.rejected_streak += 1;
                        if self.rejected_streak >= self.cfg.max_rejected_streak {
                            self.close(CloseCode::TooManyRejected);
                        }
                    }
                }
                Err(e) => {
                    self.counters.rejected += 1;
                    self.rejected_streak += 1;
                    self.events.push_back(Event::Rejected(e));
                    if self.state != State::Session
                        || self.rejected_streak >= self.cfg.max_rejected_streak
                    {
                        self.close(CloseCode::TooManyRejected);
                    }
                }
            }
            return;
        }
        match Message::decode(payload) {
            Ok(m) => {
                self.counters.received += 1;
                if self.handle_message(m) {
                    self.last_valid_us = now_us;
                }
            }
            Err(e) => {
                self.counters.rejected += 1;
                self.events.push_back(Event::Rejected(e));
                self.close(CloseCode::ProtocolViolation);
            }
        }
    }

    fn keyed(&self) -> bool {
        self.cfg.auth == AuthMode::Keyed
    }

    fn start_session_keys(&mut self) {
        let (l, f) = match self.cfg.role {
            Role::Leader => (self.nonce, self.peer_nonce),
            Role::Follower => (self.peer_nonce, self.nonce),
        };
        let key = if self.keyed() {
            self.cfg.key.map(|k| auth::session_key(&k, &l, &f))
        } else {
            None
        };
        let (mine, theirs) = match self.cfg.role {
            Role::Leader => (b'L', b'F'),
            Role::Follower => (b'F', b'L'),
        };
        self.sealer = Some(Sealer::new(key, mine));
        self.opener = Some(Opener::new(key, theirs));
    }

    /// Our parameters, first sealed frame of our direction.
    fn send_parameters(&mut self) {
        let parameters = self.cfg.parameters;
        self.send_sealed(&Message::Parameters {
            parameters,
            digest: parameters.digest(),
        });
    }

    /// Compare the peer's parameters with ours; on a difference, report it and close.
    fn check_parameters(&mut self, theirs: &SessionParameters, digest: &[u8; 32]) -> bool {
        if theirs.digest() != *digest {
            self.close(CloseCode::ProtocolViolation);
            return false;
        }
        if let Some(m) = self.cfg.parameters.first_difference(theirs) {
            self.events.push_back(Event::ParameterMismatch(m));
            self.close(CloseCode::ConfigMismatch);
            return false;
        }
        true
    }

    fn authorise(&mut self) {
        self.state = State::Session;
        let peer = match self.cfg.role {
            Role::Leader => self.peer_identity.clone(),
            Role::Follower => self.cfg.identity.clone(),
        };
        self.events.push_back(Event::Authorised { peer });
    }

    /// Act on one decoded message. Returns whether it was accepted and used
    /// (only such frames feed the watchdog).
    fn handle_message(&mut self, m: Message) -> bool {
        use Message as M;
        let key = self.cfg.key.unwrap_or([0; 32]);
        match (self.state, self.cfg.role, m) {
            (_, _, M::Close { code }) => self.peer_closed(code),
            (
                State::AwaitHello,
                role,
                M::Hello {
                    version,
                    role: peer_role,
                    auth,
                },
            ) => {
                if version != PROTOCOL_VERSION {
                    if role == Role::Leader {
                        self.send_clear(&self.hello());
                    }
                    self.close(CloseCode::VersionMismatch);
                    return false;
                }
                if peer_role == role || auth != self.cfg.auth {
                    self.close(CloseCode::ConfigMismatch);
                    return false;
                }
                match role {
                    Role::Leader => {
                        self.send_clear(&self.hello());
                        self.send_clear(&M::IdentityRequest);
                        self.state = State::AwaitIdentity;
                    }
                    Role::Follower => self.state = State::AwaitIdentityRequest,
                }
            }
            (State::AwaitIdentityRequest, Role::Follower, M::IdentityRequest) => {
                let name = self.cfg.identity.clone();
                self.send_clear(&M::Identity { name });
                self.state = State::AwaitPuzzle;
            }
            (State::AwaitIdentity, Role::Leader, M::Identity { name }) => {
                if !self.cfg.allowed_identities.contains(&name) {
                    self.close(CloseCode::UnknownIdentity);
                    return false;
                }
                self.peer_identity = name;
                self.send_clear(&M::Puzzle {
                    challenge: self.puzzle,
                });
                self.state = State::AwaitPuzzleAnswer;
            }
            (State::AwaitPuzzle, Role::Follower, M::Puzzle { challenge }) => {
                self.send_clear(&M::PuzzleAnswer {
                    answer: auth::puzzle_answer(challenge),
                });
                self.state = if self.keyed() {
                    State::AwaitKeyChallenge
                } else {
                    State::AwaitParameters
                };
                if !self.keyed() {
                    self.start_session_keys();
                    self.send_parameters();
                }
            }
            (State::AwaitPuzzleAnswer, Role::Leader, M::PuzzleAnswer { answer }) => {
                if answer != auth::puzzle_answer(self.puzzle) {
                    self.close(CloseCode::BadPuzzle);
                    return false;
                }
                if self.keyed() {
                    self.send_clear(&M::KeyChallenge { nonce: self.nonce });
                    self.state = State::AwaitKeyResponse;
                } else {
                    self.start_session_keys();
                    self.send_parameters();
                    self.state = State::AwaitParameters;
                }
            }
            (State::AwaitKeyChallenge, Role::Follower, M::KeyChallenge { nonce }) => {
                self.peer_nonce = nonce;
                let mac = auth::follower_proof(&key, &nonce, &self.nonce, &self.cfg.identity);
                self.send_clear(&M::KeyResponse {
                    nonce: self.nonce,
                    mac,
                });
                self.state = State::AwaitKeyConfirm;
            }
            (State::AwaitKeyResponse, Role::Leader, M::KeyResponse { nonce, mac }) => {
                if !auth::verify_follower_proof(
                    &key,
                    &self.nonce,
                    &nonce,
                    &self.peer_identity,
                    &mac,
                ) {
                    self.close(CloseCode::BadKey);
                    return false;
                }
                self.peer_nonce = nonce;
                self.send_clear(&M::KeyConfirm {
                    mac: auth::leader_proof(&key, &self.nonce, &nonce),
                });
                self.start_session_keys();
                self.send_parameters();
                self.state = State::AwaitParameters;
            }
            (State::AwaitKeyConfirm, Role::Follower, M::KeyConfirm { mac }) => {
                if !auth::verify_leader_proof(&key, &self.peer_nonce, &self.nonce, &mac) {
                    self.close(CloseCode::BadKey);
                    return false;
                }
                self.start_session_keys();
                self.send_parameters();
                self.state = State::AwaitParameters;
            }
            (State::AwaitParameters, role, M::Parameters { parameters, digest }) => {
                if !self.check_parameters(&parameters, &digest) {
                    return false;
                }
                match role {
                    Role::Leader => {
                        self.send_sealed(&M::Authorised {
                            watchdog_ms: self.cfg.parameters.watchdog_ms,
                        });
                        self.authorise();
                    }
                    Role::Follower => self.state = State::AwaitAuthorised,
                }
            }
            (State::AwaitAuthorised, Role::Follower, M::Authorised { watchdog_ms }) => {
                // Already compared in Parameters; a different value here is a
                // peer that contradicts itself.
                if watchdog_ms != self.cfg.parameters.watchdog_ms {
                    self.close(CloseCode::ConfigMismatch);
                    return false;
                }
                self.authorise();
            }
            (State::Session, Role::Follower, M::LeaderState(s)) => {
                match self.cfg.limits.check_leader(&s) {
                    Ok(()) => {
                        self.invalid_streak = 0;
                        self.events.push_back(Event::Leader(s));
                    }
                    Err(v) => {
                        self.invalid(v);
                        return false;
                    }
                }
            }
            (State::Session, Role::Leader, M::FollowerState(s)) => {
                match self.cfg.limits.check_follower(&s) {
                    Ok(()) => {
                        self.invalid_streak = 0;
                        self.events.push_back(Event::Follower(s));
                    }
                    Err(v) => {
                        self.invalid(v);
                        return false;
                    }
                }
            }
            (State::Session, _, M::SwitchOff) => self.events.push_back(Event::PartnerSwitchOff),
            (State::Session, _, M::Shutdown { reason }) => {
                self.events.push_back(Event::PartnerShutdown(reason))
            }
            (state, _, _) => {
                self.counters.rejected += 1;
                self.events
                    .push_back(Event::Rejected(ProtocolError::Unexpected {
                        state: state.name(),
                    }));
                if state != State::Session {
                    self.close(CloseCode::ProtocolViolation);
                }
                return false;
            }
        }
        true
    }

    fn invalid(&mut self, v: Violation) {
        self.counters.invalid += 1;
        self.invalid_streak += 1;
        self.events.push_back(Event::InvalidData(v));
        if self.invalid_streak >= self.cfg.max_invalid_streak {
            self.close(CloseCode::InvalidData);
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
