//! The datagram half of a UDP session (`PROTOCOL.md` §9): state frames
//! sealed as datagrams, and the rules for the ones received. The handshake
//! and every other session message stay on the stream.

use super::{Connection, Event, State};
use crate::channel::Arrival;
use crate::error::{CloseCode, ProtocolError};
use crate::frame::MAX_PAYLOAD;
use crate::message::{Message, Role};
use crate::params::TRANSPORT_UDP;

/// Whether `m` is a state frame: the only messages that travel in datagrams.
pub(super) fn is_state(m: &Message) -> bool {
    matches!(
        m,
        Message::LeaderState(_)
            | Message::FollowerState(_)
            | Message::CartesianLeaderState(_)
            | Message::CartesianFollowerState(_)
    )
}

impl Connection {
    /// Whether this session's states travel in datagrams
    /// (`link.transport = "udp"`, agreed in the handshake's parameters).
    pub fn is_datagram(&self) -> bool {
        self.cfg.parameters.transport == TRANSPORT_UDP
    }

    /// The next datagram to send (UDP sessions): a sealed state frame.
    pub fn poll_datagram(&mut self) -> Option<Vec<u8>> {
        self.datagrams.pop_front()
    }

    pub(super) fn send_datagram(&mut self, msg: &Message) {
        let Some(c) = self.channel.as_mut() else {
            return;
        };
        let mut out = [0u8; MAX_PAYLOAD];
        match c.seal_datagram_into(msg, &mut out) {
            Ok(n) => {
                self.datagrams.push_back(out[..n].to_vec());
                self.counters.sent += 1;
            }
            // 2⁶³ datagrams later: end the session rather than reuse a nonce.
            Err(ProtocolError::SequenceExhausted) => self.close(CloseCode::ProtocolViolation),
            Err(_) => {}
        }
    }

    /// Seal any message as a datagram without the range check, as a faulty
    /// or hostile peer holding the keys would. Only with `test-peer`.
    #[cfg(feature = "test-peer")]
    pub fn send_datagram_unchecked(&mut self, msg: &Message) {
        self.send_datagram(msg);
    }

    /// Seal arbitrary plaintext bytes as the next datagram, as a hostile
    /// peer holding the keys would. Only with `test-peer` (the fuzzer uses it).
    #[cfg(feature = "test-peer")]
    pub fn send_raw_datagram(&mut self, plaintext: &[u8]) {
        if let (Some(c), true) = (self.channel.as_mut(), plaintext.len() <= 400) {
            self.datagrams.push_back(c.seal_raw_datagram(plaintext));
        }
    }

    /// Feed one datagram received on the session's UDP socket.
    ///
    /// Only a datagram that verifies, is fresh, and carries a valid state
    /// of the partner's role is used (an event, the watchdog fed, the
    /// rejection streak cleared). A duplicate or one older than the replay
    /// window is counted (`duplicates`, `too_old`) and dropped, harmlessly:
    /// the network does that. Anything else (a bad tag, an undecodable
    /// message, a message that may not travel in a datagram, a datagram
    /// outside a UDP session) is a rejected frame, as on the stream: counted,
    /// and `max_rejected_streak` in a row close with `TooManyRejected`.
    pub fn handle_datagram(&mut self, datagram: &[u8], now_us: u64) {
        if self.state != State::Session || !self.is_datagram() {
            // Before Authorised nothing travels in datagrams; a stray one
            // (a previous session's, a probe) is not this session's business.
            if self.state == State::Session {
                self.reject(ProtocolError::Unexpected {
                    state: "session-stream",
                });
            }
            return;
        }
        let Some(channel) = self.channel.as_mut() else {
            return;
        };
        match channel.open_datagram(datagram) {
            Ok((m, arrival)) => {
                self.counters.received += 1;
                match arrival {
                    // A peer's nonce may jump by up to 2⁶³: saturate, never overflow.
                    Arrival::Newest { skipped } => {
                        self.counters.skipped = self.counters.skipped.saturating_add(skipped);
                    }
                    Arrival::Reordered => self.counters.reordered += 1,
                }
                let partner_state = matches!(
                    (self.cfg.role, &m),
                    (Role::Follower, Message::LeaderState(_))
                        | (Role::Leader, Message::FollowerState(_))
                        | (Role::Follower, Message::CartesianLeaderState(_))
                        | (Role::Leader, Message::CartesianFollowerState(_))
                );
                if !partner_state {
                    self.reject(ProtocolError::Unexpected {
                        state: "session-datagram",
                    });
                    return;
                }
                let rejected = self.counters.rejected;
                if self.handle_session(m) {
                    self.rejected_streak = 0;
                    self.last_valid_us = now_us;
                } else if self.counters.rejected > rejected {
                    // The other system's state frame (§2.2): not allowed,
                    // and counted in the streak as on the stream.
                    self.rejected_streak += 1;
                    if self.rejected_streak >= self.cfg.max_rejected_streak {
                        self.close(CloseCode::TooManyRejected);
                    }
                }
            }
            Err(ProtocolError::Duplicate { .. }) => self.counters.duplicates += 1,
            Err(ProtocolError::TooOld { .. }) => self.counters.too_old += 1,
            Err(e) => self.reject(e),
        }
    }

    /// A rejected datagram: counted, in the streak.
    fn reject(&mut self, e: ProtocolError) {
        self.counters.rejected += 1;
        self.rejected_streak += 1;
        self.events.push_back(Event::Rejected(e));
        if self.rejected_streak >= self.cfg.max_rejected_streak {
            self.close(CloseCode::TooManyRejected);
        }
    }
}
