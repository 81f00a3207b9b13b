//! The receive path of a [`Connection`]: framing, opening, the
//! sequence-number rules, and what a frame may do to the watchdog and the
//! rejection and invalid-data streaks.

use super::{Connection, Event, State};
use crate::error::{CloseCode, ProtocolError};
use crate::frame;
use crate::message::{Message, Role};
use crate::params::SYSTEM_CRS_A465;
use crate::validity::Violation;

impl Connection {
    /// Feed bytes read from the socket (any amount: they are framed
    /// [`frame::MAX_FRAME`] bytes at a time, so the buffer stays bounded).
    pub fn handle_bytes(&mut self, bytes: &[u8], now_us: u64) {
        for chunk in bytes.chunks(frame::MAX_FRAME) {
            if self.state == State::Closed {
                return;
            }
            self.decoder.push(chunk);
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
                    return;
                }
            }
        }
    }

    pub(super) fn handle_payload(&mut self, payload: &[u8], now_us: u64) {
        let Some(channel) = self.channel.as_mut() else {
            // Before the channel: Hello, the Noise messages and Close, in the clear.
            match Message::decode(payload) {
                Ok(m) => {
                    self.counters.received += 1;
                    if self.handle_clear(m, payload) {
                        self.last_valid_us = now_us;
                    }
                }
                Err(e) => {
                    self.counters.rejected += 1;
                    self.events.push_back(Event::Rejected(e));
                    self.close(CloseCode::ProtocolViolation);
                }
            }
            return;
        };
        match channel.open(payload) {
            Ok(m) => {
                self.counters.received += 1;
                // Only a frame that is accepted and used feeds the watchdog
                // and clears the rejection streak: a peer that sends
                // well-sealed frames of the wrong kind must not keep the
                // session alive.
                let rejected = self.counters.rejected;
                if self.handle_sealed(m) {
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
                if !channel.received_any() {
                    // At the edge of the channel the peer may not have it
                    // yet: a follower whose Noise message 2 failed closes in
                    // the clear. Only a clear `Close`, and only before the
                    // peer's first sealed frame (`PROTOCOL.md` §3.7).
                    if let Ok(Message::Close { code }) = Message::decode(payload) {
                        self.counters.received += 1;
                        self.peer_closed(code);
                        return;
                    }
                }
                self.counters.rejected += 1;
                self.rejected_streak += 1;
                self.events.push_back(Event::Rejected(e));
                if self.state != State::Session || matches!(e, ProtocolError::Gap { .. }) {
                    // Nothing may go wrong in the handshake, and frames
                    // removed from the stream are never tolerated.
                    self.close(CloseCode::ProtocolViolation);
                } else if self.rejected_streak >= self.cfg.max_rejected_streak {
                    self.close(CloseCode::TooManyRejected);
                }
            }
        }
    }

    /// A session message (handshake messages are `handshake::sealed`'s).
    /// Returns whether it was accepted and used.
    pub(super) fn handle_session(&mut self, m: Message) -> bool {
        use Message as M;
        // The session's system (§3.5) decides which state frames it carries:
        // the other system's are not allowed (counted as rejected).
        let cartesian = self.cfg.parameters.system == SYSTEM_CRS_A465;
        match (self.cfg.role, m) {
            (Role::Follower, M::CartesianLeaderState(s)) if cartesian => {
                match self.cfg.limits.check_cartesian_leader(&s) {
                    Ok(()) => {
                        self.invalid_streak = 0;
                        self.events.push_back(Event::CartesianLeader(s));
                    }
                    Err(v) => {
                        self.invalid(v);
                        return false;
                    }
                }
            }
            (Role::Leader, M::CartesianFollowerState(s)) if cartesian => {
                match self.cfg.limits.check_cartesian_follower(&s) {
                    Ok(()) => {
                        self.invalid_streak = 0;
                        self.events.push_back(Event::CartesianFollower(s));
                    }
                    Err(v) => {
                        self.invalid(v);
                        return false;
                    }
                }
            }
            (Role::Follower, M::LeaderState(s)) if !cartesian => {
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
            (Role::Leader, M::FollowerState(s)) if !cartesian => {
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
            (_, M::SwitchOff) => self.events.push_back(Event::PartnerSwitchOff),
            (_, M::Shutdown { reason }) => self.events.push_back(Event::PartnerShutdown(reason)),
            // The gain exchange (§10) is system 0's: the 6-DOF sides take
            // no run-time gains, so its messages are not allowed there.
            (
                Role::Follower,
                M::GainProposal {
                    id,
                    ramp_ms,
                    from,
                    to,
                },
            ) if !cartesian => self.events.push_back(Event::GainProposal {
                id,
                ramp_ms,
                from,
                to,
            }),
            (Role::Follower, M::GainStart { id, start_us }) if !cartesian => {
                self.events.push_back(Event::GainStart { id, start_us })
            }
            (Role::Leader, M::GainAnswer { id, verdict }) if !cartesian => {
                self.events.push_back(Event::GainAnswer { id, verdict })
            }
            _ => {
                self.unexpected();
                return false;
            }
        }
        true
    }

    /// A message not allowed in this state: counted; fatal in the handshake.
    pub(super) fn unexpected(&mut self) {
        self.counters.rejected += 1;
        self.events
            .push_back(Event::Rejected(ProtocolError::Unexpected {
                state: self.state.name(),
            }));
        if self.state != State::Session {
            self.close(CloseCode::ProtocolViolation);
        }
    }

    pub(super) fn invalid(&mut self, v: Violation) {
        self.counters.invalid += 1;
        self.invalid_streak += 1;
        self.events.push_back(Event::InvalidData(v));
        if self.invalid_streak >= self.cfg.max_invalid_streak {
            self.close(CloseCode::InvalidData);
        }
    }
}
