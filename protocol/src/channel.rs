//! Sealed frames (`PROTOCOL.md` §4): every frame after the handshake.
//!
//! `payload = seq: u64 LE ‖ ciphertext ‖ tag`, where the ciphertext and the
//! 16-byte tag are Noise's `ENCRYPT(k, n = seq, ad = empty, message)` with the
//! key of the sending direction from the handshake's `Split()`. The sequence
//! number is explicit, not Noise's implicit counter, so a frame that is
//! rejected does not desynchronise the channel and the same frames can later
//! travel over datagrams (snow's stateless transport). In puzzle-only mode
//! there is no key: `payload = seq ‖ message`, checked for order only.

use crate::error::ProtocolError;
use crate::frame::MAX_PAYLOAD;
use crate::message::Message;
use snow::StatelessTransportState;

/// Bytes of the AEAD tag on encrypted frames.
pub const TAG_LEN: usize = 16;

/// The last sequence number a direction's stream may use: the nonces from
/// 2⁶³ up belong to its datagrams (`PROTOCOL.md` §4, §9), which share the
/// key. At 1 kHz it is 2.9·10⁸ years away.
pub const LAST_SEQ: u64 = (1 << 63) - 1;

mod datagram;
pub use datagram::{Arrival, ReplayWindow, FIRST_DATAGRAM, LAST_DATAGRAM, WINDOW};

/// One connection's sealing and opening, both directions.
pub struct Channel {
    noise: Option<StatelessTransportState>,
    sent: u64,
    last: u64,
    /// The last datagram nonce sent ([`FIRST_DATAGRAM`] − 1 before any).
    datagram_sent: u64,
    /// The datagrams received.
    window: ReplayWindow,
}

impl core::fmt::Debug for Channel {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Channel")
            .field("encrypted", &self.noise.is_some())
            .field("sent", &self.sent)
            .field("last", &self.last)
            .finish()
    }
}

impl Channel {
    /// The channel of a finished Noise handshake.
    pub fn noise(t: StatelessTransportState) -> Self {
        Self {
            noise: Some(t),
            ..Self::clear()
        }
    }

    /// Puzzle-only mode: sequence numbers, no key.
    pub fn clear() -> Self {
        Self {
            noise: None,
            sent: 0,
            last: 0,
            datagram_sent: FIRST_DATAGRAM - 1,
            window: ReplayWindow::new(),
        }
    }

    /// Whether frames are encrypted and authenticated.
    pub fn is_encrypted(&self) -> bool {
        self.noise.is_some()
    }

    /// Whether a sealed frame from the peer has been accepted yet.
    pub fn received_any(&self) -> bool {
        self.last > 0
    }

    /// Seal `msg` into `out` (sequence numbers start at 1); returns the bytes used.
    ///
    /// # Errors
    /// [`ProtocolError::Decode`] if the message does not fit `out` or a frame.
    pub fn seal_into(&mut self, msg: &Message, out: &mut [u8]) -> Result<usize, ProtocolError> {
        let mut buf = [0u8; MAX_PAYLOAD];
        let body = msg.encode(&mut buf)?;
        let tag = if self.noise.is_some() { TAG_LEN } else { 0 };
        let n = 8 + body.len() + tag;
        if n > out.len().min(MAX_PAYLOAD) {
            return Err(ProtocolError::Decode);
        }
        if self.sent >= LAST_SEQ {
            return Err(ProtocolError::SequenceExhausted);
        }
        self.sent += 1;
        out[..8].copy_from_slice(&self.sent.to_le_bytes());
        match &self.noise {
            Some(t) => {
                t.write_message(self.sent, body, &mut out[8..n])
                    .map_err(|_| ProtocolError::Decode)?;
            }
            None => out[8..n].copy_from_slice(body),
        }
        Ok(n)
    }

    /// Seal `msg` into a new payload.
    ///
    /// # Errors
    /// As [`Channel::seal_into`].
    pub fn seal(&mut self, msg: &Message) -> Result<Vec<u8>, ProtocolError> {
        let mut out = [0u8; MAX_PAYLOAD];
        let n = self.seal_into(msg, &mut out)?;
        Ok(out[..n].to_vec())
    }

    /// Seal arbitrary plaintext (not necessarily a message), as a hostile
    /// peer holding the keys would. Only with the `test-peer` feature.
    #[cfg(feature = "test-peer")]
    pub fn seal_raw(&mut self, plaintext: &[u8]) -> Vec<u8> {
        self.sent = self.sent.min(LAST_SEQ - 1);
        let tag = if self.noise.is_some() { TAG_LEN } else { 0 };
        let mut out = vec![0u8; 8 + plaintext.len() + tag];
        self.sent += 1;
        out[..8].copy_from_slice(&self.sent.to_le_bytes());
        match &self.noise {
            Some(t) => {
                let _fits = t.write_message(self.sent, plaintext, &mut out[8..]);
            }
            None => out[8..].copy_from_slice(plaintext),
        }
        out
    }

    /// The sequence number (or datagram nonce) of a sealed `payload` (`nonce
    /// ‖ ENCRYPT(…)`, `PROTOCOL.md` §4 and §9.3) and its plaintext, written
    /// into `plain`, with its length; the stream and the datagrams share it.
    ///
    /// # Errors
    /// [`ProtocolError::Decode`] for a payload too short or too long,
    /// [`ProtocolError::BadMac`] if the tag does not verify.
    fn unseal(
        &self,
        payload: &[u8],
        plain: &mut [u8; MAX_PAYLOAD],
    ) -> Result<(u64, usize), ProtocolError> {
        let tag = if self.noise.is_some() { TAG_LEN } else { 0 };
        if payload.len() < 8 + 1 + tag || payload.len() > MAX_PAYLOAD {
            return Err(ProtocolError::Decode);
        }
        let mut s = [0u8; 8];
        s.copy_from_slice(&payload[..8]);
        let nonce = u64::from_le_bytes(s);
        let n = match &self.noise {
            Some(t) => t
                .read_message(nonce, &payload[8..], plain)
                .map_err(|_| ProtocolError::BadMac)?,
            None => {
                let body = &payload[8..];
                plain[..body.len()].copy_from_slice(body);
                body.len()
            }
        };
        Ok((nonce, n))
    }

    /// Check and decode one sealed payload.
    ///
    /// # Errors
    /// [`ProtocolError::BadMac`] if the tag does not verify (checked first),
    /// [`ProtocolError::Replay`] for a sequence number not above the last
    /// accepted, [`ProtocolError::Gap`] for one beyond the next due,
    /// [`ProtocolError::Decode`] for a short or malformed frame.
    pub fn open(&mut self, payload: &[u8]) -> Result<Message, ProtocolError> {
        let mut plain = [0u8; MAX_PAYLOAD];
        let (seq, n) = self.unseal(payload, &mut plain)?;
        if seq > LAST_SEQ {
            return Err(ProtocolError::Decode);
        }
        if seq <= self.last {
            return Err(ProtocolError::Replay {
                got: seq,
                last: self.last,
            });
        }
        // TCP delivers every frame in order: a gap means an active attacker
        // removed frames (a `SwitchOff` is easy to spot by its length).
        let expected = self.last.saturating_add(1);
        if seq != expected {
            return Err(ProtocolError::Gap { got: seq, expected });
        }
        // An authentic frame whose message does not decode still used its
        // `seq`: it is rejected (PROTOCOL.md §4), and the next frame is no gap.
        self.last = seq;
        Message::decode(&plain[..n])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An authentic frame that does not decode is rejected, but it used its
    /// `seq`: the next frame is no gap (one bad message is one rejection of
    /// the streak of PROTOCOL.md §4, not a close).
    #[test]
    fn an_undecodable_frame_consumes_its_seq() {
        let (mut a, mut b) = (Channel::clear(), Channel::clear());
        let mut bad = 1u64.to_le_bytes().to_vec();
        bad.extend_from_slice(&[0xff, 0xff, 0xff]);
        a.sent = 1;
        assert_eq!(b.open(&bad), Err(ProtocolError::Decode));
        let good = a.seal(&Message::SwitchOff).unwrap();
        assert_eq!(b.open(&good), Ok(Message::SwitchOff));
    }

    #[test]
    fn the_last_sequence_number_is_used_once_then_sealing_refuses() {
        let (mut a, mut b) = (Channel::clear(), Channel::clear());
        a.sent = LAST_SEQ - 1;
        b.last = LAST_SEQ - 1;
        let p = a.seal(&Message::SwitchOff).unwrap();
        assert_eq!(b.open(&p), Ok(Message::SwitchOff));
        assert_eq!(
            a.seal(&Message::SwitchOff),
            Err(ProtocolError::SequenceExhausted)
        );
        let mut reserved = p.clone();
        reserved[..8].copy_from_slice(&u64::MAX.to_le_bytes());
        assert_eq!(b.open(&reserved), Err(ProtocolError::Decode));
    }
}
