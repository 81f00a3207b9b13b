//! The handshake's transitions (`PROTOCOL.md` §3): Hello in the clear, the
//! Noise IK messages (keyed mode), then, sealed, identity, puzzle, the
//! leader's verdict, the parameter exchange and `Authorised`.

use super::{Connection, Event, State};
use crate::auth::puzzle_answer;
use crate::channel::Channel;
use crate::error::{CloseCode, ProtocolError};
use crate::message::{AuthMode, Message, NoiseBytes, Role};
use crate::noise;
use crate::params::SessionParameters;
use crate::PROTOCOL_VERSION;

impl Connection {
    fn keyed(&self) -> bool {
        self.cfg.auth == AuthMode::Keyed
    }

    fn hello_message(&self) -> Message {
        Message::Hello {
            version: PROTOCOL_VERSION,
            role: self.cfg.role,
            auth: self.cfg.auth,
        }
    }

    /// Queue our Hello and remember its payload for the prologue.
    pub(super) fn send_hello(&mut self) {
        let mut buf = [0u8; 16];
        if let Ok(b) = self.hello_message().encode(&mut buf) {
            self.hello = b.to_vec();
        }
        self.send_clear(&self.hello_message());
    }

    /// A message before the channel exists. `raw` is its payload (the
    /// prologue binds the Hello's exact bytes). Returns whether it was used.
    pub(super) fn handle_clear(&mut self, m: Message, raw: &[u8]) -> bool {
        match (self.state, m) {
            (_, Message::Close { code }) => self.peer_closed(code),
            (
                State::AwaitHello,
                Message::Hello {
                    version,
                    role,
                    auth,
                },
            ) => return self.hello(version, role, auth, raw),
            (State::AwaitNoise, Message::Handshake { noise }) => return self.noise(&noise),
            _ => {
                self.unexpected();
                return false;
            }
        }
        true
    }

    fn hello(&mut self, version: u16, peer_role: Role, auth: AuthMode, raw: &[u8]) -> bool {
        let leader = self.cfg.role == Role::Leader;
        if version != PROTOCOL_VERSION {
            if leader {
                self.send_hello();
            }
            self.close(CloseCode::VersionMismatch);
            return false;
        }
        if peer_role == self.cfg.role || auth != self.cfg.auth {
            if leader {
                self.send_hello();
            }
            self.close(CloseCode::ConfigMismatch);
            return false;
        }
        if leader {
            self.send_hello();
        }
        if !self.keyed() {
            self.channel = Some(Channel::clear());
            if leader {
                self.send_sealed(&Message::IdentityRequest);
                self.state = State::AwaitIdentity;
            } else {
                self.state = State::AwaitIdentityRequest;
            }
            return true;
        }
        let prologue = if leader {
            noise::prologue(raw, &self.hello)
        } else {
            noise::prologue(&self.hello, raw)
        };
        let built = match (&self.cfg.static_key, &self.cfg.leader_key, leader) {
            (Some(k), _, true) => noise::responder(k, &prologue, self.ephemeral),
            (Some(k), Some(pinned), false) => {
                noise::initiator(k, pinned, &prologue, self.ephemeral)
            }
            // Keyed mode without keys is refused by the daemons at start.
            _ => {
                self.close(CloseCode::HandshakeFailed);
                return false;
            }
        };
        // snow holds its own copy now: wipe ours.
        zeroize::Zeroize::zeroize(&mut self.ephemeral);
        let Ok(mut hs) = built else {
            self.close(CloseCode::HandshakeFailed);
            return false;
        };
        if !leader {
            let mut out = [0u8; noise::MSG1_LEN];
            let Ok(n) = hs.write_message(&[], &mut out) else {
                self.close(CloseCode::HandshakeFailed);
                return false;
            };
            self.send_clear(&Message::Handshake {
                noise: NoiseBytes(out[..n].to_vec()),
            });
        }
        self.noise = Some(hs);
        self.state = State::AwaitNoise;
        true
    }

    /// The peer's Noise message: the follower's first (leader side), or the
    /// leader's answer (follower side), which completes the handshake.
    fn noise(&mut self, msg: &NoiseBytes) -> bool {
        let Some(mut hs) = self.noise.take() else {
            self.unexpected();
            return false;
        };
        let leader = self.cfg.role == Role::Leader;
        let want = if leader {
            noise::MSG1_LEN
        } else {
            noise::MSG2_LEN
        };
        let mut payload = [0u8; 64];
        let read = (msg.0.len() == want)
            .then(|| hs.read_message(&msg.0, &mut payload))
            .and_then(Result::ok);
        if read != Some(0) {
            self.counters.rejected += 1;
            self.events
                .push_back(Event::Rejected(ProtocolError::Handshake));
            self.close(CloseCode::HandshakeFailed);
            return false;
        }
        if leader {
            let mut out = [0u8; noise::MSG2_LEN];
            let Ok(n) = hs.write_message(&[], &mut out) else {
                self.close(CloseCode::HandshakeFailed);
                return false;
            };
            self.send_clear(&Message::Handshake {
                noise: NoiseBytes(out[..n].to_vec()),
            });
        }
        let Ok(t) = hs.into_stateless_transport_mode() else {
            self.close(CloseCode::HandshakeFailed);
            return false;
        };
        self.peer_key = noise::remote_static(&t);
        self.channel = Some(Channel::noise(t));
        if leader {
            self.send_sealed(&Message::IdentityRequest);
            self.state = State::AwaitIdentity;
        } else {
            self.state = State::AwaitIdentityRequest;
        }
        true
    }

    /// Our parameters.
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

    /// A sealed message: the rest of the handshake, or a session message.
    /// Returns whether it was accepted and used (only such frames feed the
    /// watchdog).
    pub(super) fn handle_sealed(&mut self, m: Message) -> bool {
        use Message as M;
        match (self.state, self.cfg.role, m) {
            (_, _, M::Close { code }) => self.peer_closed(code),
            (State::AwaitIdentityRequest, Role::Follower, M::IdentityRequest) => {
                let name = self.cfg.identity.clone();
                self.send_sealed(&M::Identity { name });
                self.state = State::AwaitPuzzle;
            }
            (State::AwaitIdentity, Role::Leader, M::Identity { name }) => {
                // Judged with the answer, so every refusal comes at the same step.
                self.peer_identity = name;
                self.send_sealed(&M::Puzzle {
                    challenge: self.puzzle,
                });
                self.state = State::AwaitPuzzleAnswer;
            }
            (State::AwaitPuzzle, Role::Follower, M::Puzzle { challenge }) => {
                self.send_sealed(&M::PuzzleAnswer {
                    answer: puzzle_answer(challenge),
                });
                self.send_parameters();
                self.state = State::AwaitParameters;
            }
            (State::AwaitPuzzleAnswer, Role::Leader, M::PuzzleAnswer { answer }) => {
                let verdict = match (self.keyed(), self.peer_key) {
                    // No key out of a finished IK handshake cannot happen;
                    // if it ever did, refuse rather than judge without one.
                    (true, None) => Err(crate::auth::Refusal::NoKey {
                        name: self.peer_identity.clone(),
                    }),
                    (true, key) => {
                        self.cfg
                            .followers
                            .judge(&self.peer_identity, key, self.puzzle, answer)
                    }
                    (false, _) => {
                        self.cfg
                            .followers
                            .judge(&self.peer_identity, None, self.puzzle, answer)
                    }
                };
                if let Err(r) = verdict {
                    self.events.push_back(Event::Refused(r));
                    self.close(CloseCode::Refused);
                    return false;
                }
                self.send_parameters();
                self.state = State::AwaitParameters;
            }
            (State::AwaitParameters, role, M::Parameters { parameters, digest }) => {
                if !self.check_parameters(&parameters, &digest) {
                    return false;
                }
                match role {
                    Role::Leader if self.busy => {
                        self.close(CloseCode::Busy);
                        return false;
                    }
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
            // A UDP session's states travel only in datagrams (§9).
            (State::Session, _, m) if self.is_datagram() && super::datagram::is_state(&m) => {
                self.unexpected();
                return false;
            }
            (State::Session, _, m) => return self.handle_session(m),
            _ => {
                self.unexpected();
                return false;
            }
        }
        true
    }
}
