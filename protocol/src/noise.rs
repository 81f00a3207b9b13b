//! The Noise handshake of keyed mode (`PROTOCOL.md` §3.2): pattern IK, the
//! follower the initiator that knows the leader's pinned static key, both
//! Hello messages bound in the prologue.
//!
//! Sans-IO like the rest of the crate: the ephemeral key comes from the
//! caller (fresh random bytes in the daemons, fixed bytes in the worked
//! examples), through a resolver that hands snow exactly those bytes.

use crate::keys::{PrivateKey, PublicKey};
use sha2::{Digest, Sha256};
use snow::params::{CipherChoice, DHChoice, HashChoice, NoiseParams};
use snow::resolvers::{CryptoResolver, DefaultResolver, RingResolver};
use snow::types::{Cipher, Dh, Hash, Random};
use snow::{HandshakeState, StatelessTransportState};

/// The Noise protocol name.
pub const PARAMS: &str = "Noise_IK_25519_ChaChaPoly_BLAKE2s";
/// What the prologue starts with, before the two Hello payloads.
pub const PROLOGUE_LABEL: &[u8] = b"teleop/6";
/// Bytes of the initiator's (follower's) first message: `e`, encrypted `s`
/// and the tag of an empty payload.
pub const MSG1_LEN: usize = 32 + 32 + 16 + 16;
/// Bytes of the responder's (leader's) message: `e` and the tag of an empty payload.
pub const MSG2_LEN: usize = 32 + 16;

/// `PROLOGUE_LABEL ‖ follower's Hello payload ‖ leader's Hello payload`, the
/// exact postcard bytes each side sent or received.
pub fn prologue(follower_hello: &[u8], leader_hello: &[u8]) -> Vec<u8> {
    [PROLOGUE_LABEL, follower_hello, leader_hello].concat()
}

/// Randomness for snow: the caller's 32 bytes first (the ephemeral private
/// key), then SHA-256(seed ‖ counter) blocks should snow ever ask for more.
struct Seeded {
    seed: [u8; 32],
    block: u64,
}

impl Random for Seeded {
    fn try_fill_bytes(&mut self, dest: &mut [u8]) -> Result<(), snow::Error> {
        for chunk in dest.chunks_mut(32) {
            let bytes: [u8; 32] = if self.block == 0 {
                self.seed
            } else {
                Sha256::new()
                    .chain_update(self.seed)
                    .chain_update(self.block.to_le_bytes())
                    .finalize()
                    .into()
            };
            self.block += 1;
            chunk.copy_from_slice(&bytes[..chunk.len()]);
        }
        Ok(())
    }
}

/// snow's primitives with the caller's randomness: X25519 and BLAKE2s from
/// the default (RustCrypto) resolver, ChaCha20-Poly1305 from `ring`, whose
/// assembly runs a state frame in a fraction of a microsecond (the RustCrypto
/// AEAD took about 2.5 µs per frame on this host: its AVX2 intrinsics were not
/// inlined).
struct Resolver {
    seed: [u8; 32],
}

impl CryptoResolver for Resolver {
    fn resolve_rng(&self) -> Option<Box<dyn Random>> {
        Some(Box::new(Seeded {
            seed: self.seed,
            block: 0,
        }))
    }
    fn resolve_dh(&self, choice: &DHChoice) -> Option<Box<dyn Dh>> {
        DefaultResolver.resolve_dh(choice)
    }
    fn resolve_hash(&self, choice: &HashChoice) -> Option<Box<dyn Hash>> {
        DefaultResolver.resolve_hash(choice)
    }
    fn resolve_cipher(&self, choice: &CipherChoice) -> Option<Box<dyn Cipher>> {
        RingResolver.resolve_cipher(choice)
    }
}

fn params() -> NoiseParams {
    // A constant that parses: checked by the unit test below.
    PARAMS.parse().unwrap_or_else(|_| unreachable!())
}

fn builder(ephemeral: [u8; 32]) -> snow::Builder<'static> {
    snow::Builder::with_resolver(params(), Box::new(Resolver { seed: ephemeral }))
}

/// The follower's handshake: knows the leader's static key.
///
/// # Errors
/// Only if snow refuses its set-up (it does not for these parameters).
pub fn initiator(
    local: &PrivateKey,
    leader: &PublicKey,
    prologue: &[u8],
    ephemeral: [u8; 32],
) -> Result<HandshakeState, snow::Error> {
    builder(ephemeral)
        .local_private_key(local.secret())?
        .remote_public_key(leader.bytes())?
        .prologue(prologue)?
        .build_initiator()
}

/// The leader's handshake.
///
/// # Errors
/// Only if snow refuses its set-up (it does not for these parameters).
pub fn responder(
    local: &PrivateKey,
    prologue: &[u8],
    ephemeral: [u8; 32],
) -> Result<HandshakeState, snow::Error> {
    builder(ephemeral)
        .local_private_key(local.secret())?
        .prologue(prologue)?
        .build_responder()
}

/// The peer's static key of a finished handshake.
pub fn remote_static(t: &StatelessTransportState) -> Option<PublicKey> {
    let rs = t.get_remote_static()?;
    let mut k = [0u8; 32];
    (rs.len() == 32).then(|| {
        k.copy_from_slice(rs);
        PublicKey(k)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ik_handshake_authenticates_both_and_binds_the_prologue() {
        let (l, f) = (
            PrivateKey::from_bytes([0x11; 32]),
            PrivateKey::from_bytes([0x22; 32]),
        );
        let run = |pf: &[u8], pl: &[u8], pinned: PublicKey| {
            let mut i = initiator(&f, &pinned, pf, [0xE1; 32]).unwrap();
            let mut r = responder(&l, pl, [0xE2; 32]).unwrap();
            let (mut m1, mut m2, mut p) = ([0u8; 256], [0u8; 256], [0u8; 256]);
            let n1 = i.write_message(&[], &mut m1).unwrap();
            assert_eq!(n1, MSG1_LEN);
            r.read_message(&m1[..n1], &mut p).ok()?;
            let n2 = r.write_message(&[], &mut m2).unwrap();
            assert_eq!(n2, MSG2_LEN);
            i.read_message(&m2[..n2], &mut p).ok()?;
            let ti = i.into_stateless_transport_mode().unwrap();
            let tr = r.into_stateless_transport_mode().unwrap();
            Some((remote_static(&tr), remote_static(&ti)))
        };
        assert_eq!(
            run(b"a", b"a", l.public()),
            Some((Some(f.public()), Some(l.public())))
        );
        assert_eq!(run(b"a", b"b", l.public()), None, "prologues differ");
        assert_eq!(run(b"a", b"a", f.public()), None, "wrong pinned key");
    }
}
