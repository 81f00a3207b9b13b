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
    /// Parse `x25519:` and 64 hex digits (either case; surrounding white
    /// space ignored, none allowed after the colon).
    pub fn parse(text: &str) -> Option<Self> {
        hex32(text.trim().strip_prefix(PUBLIC_PREFIX)?).map(Self)
    }

    /// The 32 bytes.
    pub fn bytes(&self) -> &[u8; 32] {
        &self.0
    }
}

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

/// An X25519 private key with its public key. `Debug` does not show the secret.
#[derive(Clone)]
pub struct PrivateKey {
    secret: [u8; 32],
    public: PublicKey,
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

    /// Parse `x25519-private:` and 64 hex digits (either case; surrounding
    /// white space ignored, none allowed after the colon).
    pub fn parse(text: &str) -> Option<Self> {
        hex32(text.trim().strip_prefix(PRIVATE_PREFIX)?).map(Self::from_bytes)
    }

    /// The text form, `x25519-private:` and 64 lowercase hex digits.
    pub fn to_text(&self) -> String {
        let mut s = String::from(PRIVATE_PREFIX);
        for b in self.secret {
            s.push_str(&format!("{b:02x}"));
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
    fn rfc7748_public_key_and_text_round_trip() {
        // RFC 7748 §6.1, Alice's key pair.
        let a = "x25519-private:77076d0a7318a57d3c16c17251b26645df4c2f87ebc0992ab177fba51db92c2a";
        let k = PrivateKey::parse(a).unwrap();
        assert_eq!(
            k.public().to_string(),
            "x25519:8520f0098930a754748b7ddcb43ef75a0dbf3a0d26381af4eba4a98eaa9b4e6a"
        );
        assert_eq!(k.to_text(), a);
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
