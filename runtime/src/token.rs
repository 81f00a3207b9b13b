//! Operator endpoint bearer tokens.
//!
//! A token file holds one line: `teleop-op-` followed by 64 hex digits (256
//! random bits), then a newline. `teleop keygen --operator FILE` writes one with
//! mode 0600 and never overwrites; loading refuses a file that group or others
//! can access, like the link key ([`crate::keyfile`]). Clients send the line
//! as it is: `Authorization: Bearer $(cat FILE)`.
//!
//! The prefix keeps the two secrets apart: a link key given as a token file,
//! or a token given as a private key file, is refused with the reason.

use crate::keyfile::{self, KeyFileError};
use std::path::Path;
use subtle::ConstantTimeEq;

/// What every token starts with.
pub const PREFIX: &str = "teleop-op-";

/// A secret operator token. `Debug` does not show it.
#[derive(Clone, PartialEq, Eq)]
pub struct OperatorToken(String);

impl std::fmt::Debug for OperatorToken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("OperatorToken(<secret>)")
    }
}

impl OperatorToken {
    /// A fresh token of 256 bits from the operating system's random source.
    pub fn random() -> Self {
        let bits: [u8; 32] = rand::random();
        let hex: String = bits.iter().map(|b| format!("{b:02x}")).collect();
        Self(format!("{PREFIX}{hex}"))
    }

    /// A token from its text (surrounding whitespace ignored); `None` unless it
    /// is [`PREFIX`] and 64 hex digits.
    pub fn parse(text: &str) -> Option<Self> {
        let t = text.trim();
        let hex = t.strip_prefix(PREFIX)?;
        (hex.len() == 64 && hex.bytes().all(|b| b.is_ascii_hexdigit())).then(|| Self(t.into()))
    }

    /// The text a client sends after `Bearer `.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Whether `presented` is this token, compared in time independent of
    /// where they differ (the length is public: it is fixed by the format).
    pub fn verify(&self, presented: &[u8]) -> bool {
        self.0.as_bytes().ct_eq(presented).into()
    }
}

/// Write `token` to a new file at `path` with mode 0600; never overwrites.
///
/// # Errors
/// [`KeyFileError`] if the file exists or cannot be written.
pub fn write(path: &Path, token: &OperatorToken) -> Result<(), KeyFileError> {
    keyfile::write_private(path, token.as_str())
}

/// Write a fresh token to `path` with mode 0600; never overwrites.
///
/// # Errors
/// [`KeyFileError`] if the file exists or cannot be written.
pub fn generate(path: &Path) -> Result<(), KeyFileError> {
    write(path, &OperatorToken::random())
}

/// Read a token, refusing files that group or others can access.
///
/// # Errors
/// [`KeyFileError`] naming the file and how to fix it.
pub fn load(path: &Path) -> Result<OperatorToken, KeyFileError> {
    let text = keyfile::read_private(path)?;
    OperatorToken::parse(&text).ok_or_else(|| KeyFileError::TokenFormat {
        path: path.display().to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generate_load_verify_and_refuse_bad_files() {
        let dir = std::env::temp_dir().join(format!("teleop-token-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("operator.token");
        let _ = std::fs::remove_file(&p);
        generate(&p).unwrap();
        let t = load(&p).unwrap();
        assert!(t.as_str().starts_with(PREFIX) && t.as_str().len() == PREFIX.len() + 64);
        assert!(t.verify(t.as_str().as_bytes()));
        assert!(!t.verify(OperatorToken::random().as_str().as_bytes()));
        assert!(!t.verify(&t.as_str().as_bytes()[..40]));
        assert!(!t.verify(b""));
        assert!(!format!("{t:?}").contains(&t.as_str()[PREFIX.len()..]));
        assert!(matches!(generate(&p), Err(KeyFileError::Exists { .. })));
        // a link key is not a token, nor a token a link key
        let key = dir.join("link.key");
        let _ = std::fs::remove_file(&key);
        let _ = std::fs::remove_file(keyfile::public_path(&key));
        keyfile::generate(&key, "follower-1").unwrap();
        let e = load(&key).unwrap_err();
        assert!(e.to_string().contains("teleop keygen --operator"), "{e}");
        assert!(keyfile::load(&p).is_err());
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o640)).unwrap();
            let e = load(&p).unwrap_err();
            assert!(e.to_string().contains("chmod 600"), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn parse_accepts_only_the_format() {
        let hex = "0123456789abcdef".repeat(4);
        assert!(OperatorToken::parse(&format!("{PREFIX}{hex}\n")).is_some());
        assert!(OperatorToken::parse(&hex).is_none());
        assert!(OperatorToken::parse(&format!("{PREFIX}{}", &hex[1..])).is_none());
        assert!(OperatorToken::parse(&format!("{PREFIX}{}g", &hex[1..])).is_none());
        assert!(OperatorToken::parse("").is_none());
    }
}
