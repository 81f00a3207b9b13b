//! The puzzle of 000 §4.1, the pre-shared-key proofs, session keys and sealed frames.
//!
//! Sealed payload (after the key exchange; see `PROTOCOL.md`):
//! `seq: u64 LE ‖ message (postcard) ‖ tag` where
//! `tag = HMAC-SHA256(session_key, direction ‖ seq ‖ message)[..16]` and
//! `direction` is `b'L'` for leader→follower and `b'F'` for follower→leader, so a
//! frame cannot be reflected back to its sender. In puzzle-only mode the tag is
//! absent (0 bytes) and only the sequence number is checked.

use crate::error::ProtocolError;
use crate::message::Message;
use hmac::{Hmac, Mac};
use sha2::Sha256;

type HmacSha256 = Hmac<Sha256>;

/// Bytes of the truncated tag on sealed frames.
pub const TAG_LEN: usize = 16;

/// The answer to a puzzle: its bits reversed (000 §4.1).
pub fn puzzle_answer(challenge: u64) -> u64 {
    challenge.reverse_bits()
}

fn mac(key: &[u8; 32], parts: &[&[u8]]) -> HmacSha256 {
    // HMAC accepts keys of any length; 32 bytes cannot fail.
    let mut m = <HmacSha256 as Mac>::new_from_slice(key).unwrap_or_else(|_| unreachable!());
    for p in parts {
        m.update(p);
    }
    m
}

fn tag32(m: HmacSha256) -> [u8; 32] {
    m.finalize().into_bytes().into()
}

/// `HMAC(K, "teleop-v1 follower" ‖ N_L ‖ N_F ‖ identity)`: the follower's proof.
pub fn follower_proof(
    key: &[u8; 32],
    nonce_l: &[u8; 32],
    nonce_f: &[u8; 32],
    identity: &str,
) -> [u8; 32] {
    tag32(mac(
        key,
        &[b"teleop-v1 follower", nonce_l, nonce_f, identity.as_bytes()],
    ))
}

/// `HMAC(K, "teleop-v1 leader" ‖ N_F ‖ N_L)`: the leader's proof.
pub fn leader_proof(key: &[u8; 32], nonce_l: &[u8; 32], nonce_f: &[u8; 32]) -> [u8; 32] {
    tag32(mac(key, &[b"teleop-v1 leader", nonce_f, nonce_l]))
}

/// Constant-time check of a proof computed as `expected_parts`.
fn verify(key: &[u8; 32], parts: &[&[u8]], got: &[u8]) -> bool {
    mac(key, parts).verify_slice(got).is_ok()
}

/// Verify the follower's proof in constant time.
pub fn verify_follower_proof(
    key: &[u8; 32],
    nonce_l: &[u8; 32],
    nonce_f: &[u8; 32],
    identity: &str,
    got: &[u8; 32],
) -> bool {
    verify(
        key,
        &[b"teleop-v1 follower", nonce_l, nonce_f, identity.as_bytes()],
        got,
    )
}

/// Verify the leader's proof in constant time.
pub fn verify_leader_proof(
    key: &[u8; 32],
    nonce_l: &[u8; 32],
    nonce_f: &[u8; 32],
    got: &[u8; 32],
) -> bool {
    verify(key, &[b"teleop-v1 leader", nonce_f, nonce_l], got)
}

/// `HMAC(K, "teleop-v1 session" ‖ N_L ‖ N_F)`: the key of the session's frame MACs.
pub fn session_key(key: &[u8; 32], nonce_l: &[u8; 32], nonce_f: &[u8; 32]) -> [u8; 32] {
    tag32(mac(key, &[b"teleop-v1 session", nonce_l, nonce_f]))
}

/// Seals outgoing session frames in one direction.
#[derive(Debug, Clone)]
pub struct Sealer {
    key: Option<[u8; 32]>,
    direction: u8,
    seq: u64,
}

impl Sealer {
    /// `key: None` for puzzle-only mode; `direction` is `b'L'` or `b'F'`.
    pub fn new(key: Option<[u8; 32]>, direction: u8) -> Self {
        Self {
            key,
            direction,
            seq: 0,
        }
    }

    /// Build the sealed payload of `msg` (sequence numbers start at 1).
    ///
    /// # Errors
    /// If the message does not fit a frame.
    pub fn seal(&mut self, msg: &Message) -> Result<Vec<u8>, ProtocolError> {
        let mut buf = [0u8; crate::frame::MAX_PAYLOAD];
        let body = msg.encode(&mut buf)?;
        self.seq += 1;
        let seq = self.seq.to_le_bytes();
        let mut out = Vec::with_capacity(8 + body.len() + TAG_LEN);
        out.extend_from_slice(&seq);
        out.extend_from_slice(body);
        if let Some(k) = &self.key {
            let t = tag32(mac(k, &[&[self.direction], &seq, body]));
            out.extend_from_slice(&t[..TAG_LEN]);
        }
        Ok(out)
    }
}

/// Opens incoming session frames from one direction, rejecting forged,
/// replayed and reordered ones.
#[derive(Debug, Clone)]
pub struct Opener {
    key: Option<[u8; 32]>,
    direction: u8,
    last: u64,
}

impl Opener {
    /// `key: None` for puzzle-only mode; `direction` is the sender's (`b'L'` or `b'F'`).
    pub fn new(key: Option<[u8; 32]>, direction: u8) -> Self {
        Self {
            key,
            direction,
            last: 0,
        }
    }

    /// Check and decode one sealed payload.
    ///
    /// # Errors
    /// [`ProtocolError::BadMac`] (checked first, in constant time),
    /// [`ProtocolError::Replay`] for a sequence number not above the last
    /// accepted, [`ProtocolError::Decode`] for a malformed body.
    pub fn open(&mut self, payload: &[u8]) -> Result<Message, ProtocolError> {
        let tag_len = if self.key.is_some() { TAG_LEN } else { 0 };
        if payload.len() < 8 + 1 + tag_len {
            return Err(ProtocolError::Decode);
        }
        let (seq_bytes, rest) = payload.split_at(8);
        let (body, tag) = rest.split_at(rest.len() - tag_len);
        if let Some(k) = &self.key {
            let m = mac(k, &[&[self.direction], seq_bytes, body]);
            if m.verify_truncated_left(tag).is_err() {
                return Err(ProtocolError::BadMac);
            }
        }
        let mut s = [0u8; 8];
        s.copy_from_slice(seq_bytes);
        let seq = u64::from_le_bytes(s);
        if seq <= self.last {
            return Err(ProtocolError::Replay {
                got: seq,
                last: self.last,
            });
        }
        let msg = Message::decode(body)?;
        self.last = seq;
        Ok(msg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn puzzle_is_bit_reversal() {
        assert_eq!(puzzle_answer(1), 1 << 63);
        assert_eq!(puzzle_answer(0x0000_0000_0000_00F0), 0x0F00_0000_0000_0000);
        assert_eq!(
            puzzle_answer(puzzle_answer(0xDEAD_BEEF_1234_5678)),
            0xDEAD_BEEF_1234_5678
        );
    }

    #[test]
    fn sealed_frames_reject_forgery_replay_and_reflection() {
        let k = [7u8; 32];
        let mut tx = Sealer::new(Some(k), b'L');
        let mut rx = Opener::new(Some(k), b'L');
        let a = tx.seal(&Message::SwitchOff).unwrap();
        let b = tx.seal(&Message::IdentityRequest).unwrap();
        assert_eq!(rx.open(&a).unwrap(), Message::SwitchOff);
        assert_eq!(rx.open(&a), Err(ProtocolError::Replay { got: 1, last: 1 }));
        let mut forged = b.clone();
        let n = forged.len();
        forged[n - 1] ^= 1;
        assert_eq!(rx.open(&forged), Err(ProtocolError::BadMac));
        // a frame of the other direction does not verify
        let mut back = Opener::new(Some(k), b'F');
        assert_eq!(back.open(&b), Err(ProtocolError::BadMac));
        assert_eq!(rx.open(&b).unwrap(), Message::IdentityRequest);
        // wrong key
        let mut other = Opener::new(Some([8u8; 32]), b'L');
        assert_eq!(
            other.open(&tx.seal(&Message::SwitchOff).unwrap()),
            Err(ProtocolError::BadMac)
        );
    }

    #[test]
    fn proofs_depend_on_key_nonces_and_identity() {
        let (k, nl, nf) = ([1u8; 32], [2u8; 32], [3u8; 32]);
        let p = follower_proof(&k, &nl, &nf, "arm-1");
        assert!(verify_follower_proof(&k, &nl, &nf, "arm-1", &p));
        assert!(!verify_follower_proof(&k, &nl, &nf, "arm-2", &p));
        assert!(!verify_follower_proof(&[9u8; 32], &nl, &nf, "arm-1", &p));
        let q = leader_proof(&k, &nl, &nf);
        assert!(verify_leader_proof(&k, &nl, &nf, &q));
        assert!(!verify_leader_proof(&k, &nf, &nl, &q));
        assert_ne!(session_key(&k, &nl, &nf), session_key(&k, &nf, &nl));
    }
}
