//! Static keys of the Noise channel: X25519 key pairs and their text forms
//! (`PROTOCOL.md` §6).
//!
//! A public key is written `x25519:` followed by its 32 bytes as 64 hex
//! digits; a private key `x25519-private:` and 64 hex digits. The public key
//! is derived from the private one (X25519 with the base point, RFC 7748), so
//! a key file holds only the private key.

use snow::params::DHChoice;
use snow::resolvers::{CryptoResolver, DefaultResolver};

/// Text prefix of a public key.
pub const PUBLIC_PREFIX: &str = "x25519:";
/// Text prefix of a private key.
pub const PRIVATE_PREFIX: &str = "x25519-private:";

/// An X25519 public key: a peer's identity on the wire.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct PublicKey(pub [u8; 32]);

impl PublicKey {
    /// Parse `x25519:` and 64 hex digits (either case; spaces and tabs
    /// around the whole ignored, none allowed after the colon).
    pub fn parse(text: &str) -> Option<Self> {
        hex32(text.trim_matches([' ', '\t']).strip_prefix(PUBLIC_PREFIX)?).map(Self)
    }

    /// The 32 bytes.
    pub fn bytes(&self) -> &[u8; 32] {
        &self.0
    }

    /// Why these bytes cannot be a peer's key, if they cannot (`PROTOCOL.md`
    /// §6): bit 255 set (X25519 ignores that bit, so it is no key `keygen`
    /// writes, and it aliases another value), or one of the seven values
    /// under 2²⁵⁵ that encode a point of small order, the list libsodium
    /// refuses (X25519 of any private key with them is a fixed value, so a
    /// Noise handshake pinned to one authenticates nobody).
    pub fn weakness(&self) -> Option<&'static str> {
        if self.0[31] & 0x80 != 0 {
            return Some("its bit 255 (the top bit of the last byte) is set");
        }
        SMALL_ORDER
            .iter()
            .any(|w| hex32(w) == Some(self.0))
            .then_some("it is a point of small order, which authenticates nobody")
    }
}

/// The encodings below 2²⁵⁵ of the points of small order on Curve25519
/// (libsodium's list): 0, 1, the two points of order 8, p − 1, p and p + 1.
const SMALL_ORDER: [&str; 7] = [
    "0000000000000000000000000000000000000000000000000000000000000000",
    "0100000000000000000000000000000000000000000000000000000000000000",
    "e0eb7a7c3b41b8ae1656e3faf19fc46ada098deb9c32b1fd866205165f49b800",
    "5f9c95bca3508c24b1d0b1559c83ef5b04445cc4581c8e86d8224eddd09f1157",
    "ecffffffffffffffffffffffffffffffffffffffffffffffffffffffffffff7f",
    "edffffffffffffffffffffffffffffffffffffffffffffffffffffffffffff7f",
    "eeffffffffffffffffffffffffffffffffffffffffffffffffffffffffffff7f",
];

impl core::fmt::Display for PublicKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(PUBLIC_PREFIX)?;
        write_hex(f, &self.0)
    }
}

impl core::fmt::Debug for PublicKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        core::fmt::Display::fmt(self, f)
    }
}

/// An X25519 private key with its public key. `Debug` does not show the
/// secret, and every copy wipes it when dropped.
#[derive(Clone)]
pub struct PrivateKey {
    secret: [u8; 32],
    public: PublicKey,
}

impl Drop for PrivateKey {
    fn drop(&mut self) {
        zeroize::Zeroize::zeroize(&mut self.secret);
    }
}

impl core::fmt::Debug for PrivateKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "PrivateKey(<secret>, public {})", self.public)
    }
}

impl PrivateKey {
    /// A private key from 32 bytes (fresh random bytes for a new key; X25519
    /// clamps them, RFC 7748 §5).
    pub fn from_bytes(secret: [u8; 32]) -> Self {
        let public = PublicKey(derive_public(&secret));
        Self { secret, public }
    }

    /// Parse `x25519-private:` and 64 hex digits (either case; spaces and
    /// tabs around the whole ignored, none allowed after the colon).
    pub fn parse(text: &str) -> Option<Self> {
        hex32(
            text.trim_matches([' ', '\t'])
                .strip_prefix(PRIVATE_PREFIX)?,
        )
        .map(Self::from_bytes)
    }

    /// The text form, `x25519-private:` and 64 lowercase hex digits, wiped
    /// when dropped.
    pub fn to_text(&self) -> zeroize::Zeroizing<String> {
        let mut s = zeroize::Zeroizing::new(String::with_capacity(PRIVATE_PREFIX.len() + 64));
        s.push_str(PRIVATE_PREFIX);
        // Digit by digit: no temporary string holds part of the secret.
        const HEX: &[u8; 16] = b"0123456789abcdef";
        for b in self.secret {
            s.push(char::from(HEX[usize::from(b >> 4)]));
            s.push(char::from(HEX[usize::from(b & 0x0f)]));
        }
        s
    }

    /// The public key.
    pub fn public(&self) -> PublicKey {
        self.public
    }

    /// The secret bytes, for the Noise handshake.
    pub(crate) fn secret(&self) -> &[u8; 32] {
        &self.secret
    }
}

/// `X25519(secret, 9)`: the public key of `secret`, by snow's own DH.
fn derive_public(secret: &[u8; 32]) -> [u8; 32] {
    let mut out = [0u8; 32];
    // The default resolver always provides Curve25519 (feature `use-curve25519`).
    if let Some(mut dh) = DefaultResolver.resolve_dh(&DHChoice::Curve25519) {
        dh.set(secret);
        out.copy_from_slice(dh.pubkey());
    }
    out
}

fn hex32(s: &str) -> Option<[u8; 32]> {
    let b = s.as_bytes();
    if b.len() != 64 || !b.iter().all(u8::is_ascii_hexdigit) {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(out)
}

fn write_hex(f: &mut core::fmt::Formatter<'_>, b: &[u8]) -> core::fmt::Result {
    b.iter().try_for_each(|x| write!(f, "{x:02x}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_order_points_and_the_top_bit_are_refused_and_real_keys_are_not() {
        let mut dh = DefaultResolver
            .resolve_dh(&DHChoice::Curve25519)
            .expect("curve25519");
        dh.set(&[7u8; 32]);
        for w in SMALL_ORDER {
            let k = PublicKey(hex32(w).unwrap());
            assert!(k.weakness().is_some(), "{w}");
            // What makes them weak: X25519 with them is all zeros, whatever
            // the private key (for 0, 1, p − 1, p, p + 1 and the order-8 points).
            let mut out = [0xffu8; 32];
            let zero = dh.dh(&k.0, &mut out).is_err() || out == [0u8; 32];
            assert!(zero, "{w}: {out:?}");
        }
        let mut top = PrivateKey::from_bytes([3u8; 32]).public();
        assert_eq!(top.weakness(), None);
        top.0[31] |= 0x80;
        assert!(top.weakness().unwrap().contains("bit 255"));
        for seed in 0..64u8 {
            assert_eq!(PrivateKey::from_bytes([seed; 32]).public().weakness(), None);
        }
    }

    #[test]
    fn rfc7748_public_key_and_text_round_trip() {
        // RFC 7748 §6.1, Alice's key pair.
        let a = "x25519-private:77076d0a7318a57d3c16c17251b26645df4c2f87ebc0992ab177fba51db92c2a";
        let k = PrivateKey::parse(a).unwrap();
        assert_eq!(
            k.public().to_string(),
            "x25519:8520f0098930a754748b7ddcb43ef75a0dbf3a0d26381af4eba4a98eaa9b4e6a"
        );
        assert_eq!(k.to_text().as_str(), a);
        assert_eq!(PublicKey::parse(&k.public().to_string()), Some(k.public()));
        assert!(
            !format!("{k:?}").contains("77076d"),
            "Debug hides the secret"
        );
        for bad in [
            "",
            "x25519:12",
            "8520f0098930a754748b7ddcb43ef75a0dbf3a0d26381af4eba4a98eaa9b4e6a",
            "x25519:zz20f0098930a754748b7ddcb43ef75a0dbf3a0d26381af4eba4a98eaa9b4e6a",
        ] {
            assert_eq!(PublicKey::parse(bad), None, "{bad}");
        }
    }
}
