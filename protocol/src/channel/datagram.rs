//! Sealed datagrams (`PROTOCOL.md` §9): the session's state frames over
//! UDP, with the same key as the stream and nonces of their own half.
//!
//! `datagram = nonce: u64 LE ‖ ENCRYPT(k, n = nonce, ad = empty, message)`,
//! the sealed frame of §4 without a length prefix (the datagram has one).
//! Nonces run from 2⁶³ + 1 to 2⁶⁴ − 2, so they never meet the stream's
//! sequence numbers (1 … 2⁶³ − 1) under the shared key. Datagrams may be
//! lost, duplicated or reordered: the receiver keeps a sliding
//! [`ReplayWindow`] of the last [`WINDOW`] nonces, checked only after the
//! tag has verified, so a forger cannot move it.

use super::{Channel, TAG_LEN};
use crate::error::ProtocolError;
use crate::frame::MAX_PAYLOAD;
use crate::message::Message;

/// The first datagram nonce of a direction.
pub const FIRST_DATAGRAM: u64 = (1 << 63) + 1;

/// The last datagram nonce a direction may use (Noise reserves 2⁶⁴ − 1).
pub const LAST_DATAGRAM: u64 = u64::MAX - 1;

/// Nonces the replay window remembers below the newest accepted: 256
/// datagrams, 256 ms of state at 1 kHz. One older than that is refused.
pub const WINDOW: u64 = 256;

const WORDS: usize = (WINDOW / 64) as usize;

/// Where an accepted datagram stood in the order of nonces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    /// Above every nonce accepted so far (`skipped` nonces in between have
    /// not arrived: lost, or still on their way).
    Newest {
        /// Nonces between the previous newest and this one.
        skipped: u64,
    },
    /// Below the newest but never seen and within the window: reordered.
    Reordered,
}

/// The nonces accepted within [`WINDOW`] of the newest (RFC 6479's
/// sliding window, as IPsec and WireGuard keep one). Bit `d` of the
/// bitmap is the nonce `newest − d`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReplayWindow {
    newest: u64,
    bits: [u64; WORDS],
}

impl Default for ReplayWindow {
    fn default() -> Self {
        Self::new()
    }
}

impl ReplayWindow {
    /// Nothing received.
    pub const fn new() -> Self {
        Self {
            newest: FIRST_DATAGRAM - 1,
            bits: [0; WORDS],
        }
    }

    /// The newest nonce accepted ([`FIRST_DATAGRAM`] − 1 before any).
    pub fn newest(&self) -> u64 {
        self.newest
    }

    fn bit(&self, d: u64) -> bool {
        self.bits[(d / 64) as usize] >> (d % 64) & 1 == 1
    }

    fn set(&mut self, d: u64) {
        self.bits[(d / 64) as usize] |= 1 << (d % 64);
    }

    /// Move every remembered nonce `by` places further from the newest.
    fn shift(&mut self, by: u64) {
        if by >= WINDOW {
            self.bits = [0; WORDS];
            return;
        }
        let (words, rest) = ((by / 64) as usize, by % 64);
        for i in (0..WORDS).rev() {
            let lo = i.checked_sub(words).map_or(0, |j| self.bits[j]);
            let below = i
                .checked_sub(words + 1)
                .filter(|_| rest > 0)
                .map_or(0, |j| self.bits[j] >> (64 - rest));
            self.bits[i] = if rest == 0 { lo } else { lo << rest | below };
        }
    }

    /// Whether `nonce` may be accepted, without recording it.
    ///
    /// # Errors
    /// [`ProtocolError::Duplicate`] or [`ProtocolError::TooOld`].
    pub fn check(&self, nonce: u64) -> Result<Arrival, ProtocolError> {
        if nonce > self.newest {
            return Ok(Arrival::Newest {
                skipped: nonce - self.newest - 1,
            });
        }
        let d = self.newest - nonce;
        if d >= WINDOW {
            return Err(ProtocolError::TooOld {
                got: nonce,
                newest: self.newest,
            });
        }
        if self.bit(d) {
            return Err(ProtocolError::Duplicate { got: nonce });
        }
        Ok(Arrival::Reordered)
    }

    /// Record `nonce` as accepted (after [`ReplayWindow::check`] passed).
    pub fn mark(&mut self, nonce: u64) {
        if nonce > self.newest {
            self.shift(nonce - self.newest);
            self.newest = nonce;
            self.set(0);
        } else if self.newest - nonce < WINDOW {
            self.set(self.newest - nonce);
        }
    }
}

impl Channel {
    /// Seal `msg` as the next datagram of this direction into `out`;
    /// returns the bytes used.
    ///
    /// # Errors
    /// [`ProtocolError::Decode`] if it does not fit,
    /// [`ProtocolError::SequenceExhausted`] after [`LAST_DATAGRAM`].
    pub fn seal_datagram_into(
        &mut self,
        msg: &Message,
        out: &mut [u8],
    ) -> Result<usize, ProtocolError> {
        let mut buf = [0u8; MAX_PAYLOAD];
        let body = msg.encode(&mut buf)?;
        let tag = if self.noise.is_some() { TAG_LEN } else { 0 };
        let n = 8 + body.len() + tag;
        if n > out.len().min(MAX_PAYLOAD) {
            return Err(ProtocolError::Decode);
        }
        if self.datagram_sent >= LAST_DATAGRAM {
            return Err(ProtocolError::SequenceExhausted);
        }
        self.datagram_sent += 1;
        let nonce = self.datagram_sent;
        out[..8].copy_from_slice(&nonce.to_le_bytes());
        match &self.noise {
            Some(t) => {
                t.write_message(nonce, body, &mut out[8..n])
                    .map_err(|_| ProtocolError::Decode)?;
            }
            None => out[8..n].copy_from_slice(body),
        }
        Ok(n)
    }

    /// Seal arbitrary plaintext as the next datagram, as a hostile peer
    /// holding the keys would. Only with the `test-peer` feature.
    #[cfg(feature = "test-peer")]
    pub fn seal_raw_datagram(&mut self, plaintext: &[u8]) -> Vec<u8> {
        self.datagram_sent = self.datagram_sent.min(LAST_DATAGRAM - 1) + 1;
        let tag = if self.noise.is_some() { TAG_LEN } else { 0 };
        let mut out = vec![0u8; 8 + plaintext.len() + tag];
        out[..8].copy_from_slice(&self.datagram_sent.to_le_bytes());
        match &self.noise {
            Some(t) => {
                let _fits = t.write_message(self.datagram_sent, plaintext, &mut out[8..]);
            }
            None => out[8..].copy_from_slice(plaintext),
        }
        out
    }

    /// Check and decode one datagram: length, tag, nonce range, replay
    /// window, message, in that order. A datagram whose tag verifies uses
    /// up its nonce even if its message does not decode.
    ///
    /// # Errors
    /// [`ProtocolError::Decode`] for a short, long or out-of-range datagram
    /// or an undecodable message, [`ProtocolError::BadMac`],
    /// [`ProtocolError::Duplicate`], [`ProtocolError::TooOld`].
    pub fn open_datagram(&mut self, datagram: &[u8]) -> Result<(Message, Arrival), ProtocolError> {
        let mut plain = [0u8; MAX_PAYLOAD];
        let (nonce, n) = self.unseal(datagram, &mut plain)?;
        if !(FIRST_DATAGRAM..=LAST_DATAGRAM).contains(&nonce) {
            // A stream frame's sequence number, or the reserved nonce.
            return Err(ProtocolError::Decode);
        }
        let arrival = self.window.check(nonce)?;
        self.window.mark(nonce);
        let msg = Message::decode(&plain[..n])?;
        Ok((msg, arrival))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const B: u64 = FIRST_DATAGRAM;

    #[test]
    fn duplicates_and_old_nonces_are_refused_reordered_fresh_ones_are_not() {
        let mut w = ReplayWindow::new();
        for n in [B, B + 1, B + 3] {
            assert!(matches!(w.check(n), Ok(Arrival::Newest { .. })));
            w.mark(n);
        }
        assert_eq!(w.check(B + 5), Ok(Arrival::Newest { skipped: 1 }));
        assert_eq!(w.check(B + 2), Ok(Arrival::Reordered));
        w.mark(B + 2);
        for n in [B, B + 1, B + 2, B + 3] {
            assert_eq!(w.check(n), Err(ProtocolError::Duplicate { got: n }));
        }
        // Far ahead: everything below the window is too old, the gap is fresh.
        let top = B + 3 + WINDOW + 10;
        w.mark(top);
        assert_eq!(
            w.check(B + 3),
            Err(ProtocolError::TooOld {
                got: B + 3,
                newest: top
            })
        );
        assert_eq!(w.check(top - WINDOW + 1), Ok(Arrival::Reordered));
        assert_eq!(
            w.check(top - WINDOW),
            Err(ProtocolError::TooOld {
                got: top - WINDOW,
                newest: top
            })
        );
    }

    /// The bitmap against a plain set, for shifts within and across words.
    #[test]
    fn the_window_agrees_with_a_set_of_nonces() {
        let mut w = ReplayWindow::new();
        let mut seen = std::collections::BTreeSet::new();
        let mut newest = B - 1;
        let mut x = 12345u64;
        for _ in 0..20_000 {
            x = x
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let step = (x >> 33) % 300;
            let n = if x >> 63 == 1 {
                newest + 1 + step % 70
            } else {
                newest.saturating_sub(step).max(B)
            };
            let want = if n > newest {
                Ok(Arrival::Newest {
                    skipped: n - newest - 1,
                })
            } else if newest - n >= WINDOW {
                Err(ProtocolError::TooOld { got: n, newest })
            } else if seen.contains(&n) {
                Err(ProtocolError::Duplicate { got: n })
            } else {
                Ok(Arrival::Reordered)
            };
            assert_eq!(w.check(n), want, "nonce {n}, newest {newest}");
            if want.is_ok() {
                w.mark(n);
                seen.insert(n);
                newest = newest.max(n);
            }
        }
    }

    #[test]
    fn a_datagram_round_trips_and_a_replay_or_a_stream_frame_is_refused() {
        let (mut a, mut b) = (Channel::clear(), Channel::clear());
        let mut out = [0u8; MAX_PAYLOAD];
        let n = a.seal_datagram_into(&Message::SwitchOff, &mut out).unwrap();
        assert_eq!(&out[..8], &FIRST_DATAGRAM.to_le_bytes());
        let d = out[..n].to_vec();
        assert_eq!(
            b.open_datagram(&d),
            Ok((Message::SwitchOff, Arrival::Newest { skipped: 0 }))
        );
        assert_eq!(
            b.open_datagram(&d),
            Err(ProtocolError::Duplicate {
                got: FIRST_DATAGRAM
            })
        );
        let stream = a.seal(&Message::SwitchOff).unwrap();
        assert_eq!(b.open_datagram(&stream), Err(ProtocolError::Decode));
    }
}
