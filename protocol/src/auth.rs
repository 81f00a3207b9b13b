//! Who may connect: the puzzle of 000 §4.1 and the leader's table of
//! follower identities and their public keys, with the verdict it reaches
//! after the puzzle.
//!
//! Every refusal looks the same on the wire (`Close{Refused}`, sent after the
//! puzzle answer whatever went wrong); only the leader's log says which
//! [`Refusal`] it was, so a prober cannot learn which names exist.

use crate::keys::PublicKey;

/// The answer to a puzzle: its bits reversed (000 §4.1).
pub fn puzzle_answer(challenge: u64) -> u64 {
    challenge.reverse_bits()
}

/// A follower the leader accepts.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Follower {
    /// Its identity ([`crate::message::valid_identity`]).
    pub name: String,
    /// Its static public key; `None` in puzzle-only mode, which has no keys.
    pub key: Option<PublicKey>,
}

/// The leader's table: allowed followers, and keys refused whoever presents them.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Followers {
    /// Allowed identities with their keys.
    pub allowed: Vec<Follower>,
    /// Revoked keys (kept so the log can say "revoked" rather than "unknown").
    pub revoked: Vec<PublicKey>,
}

/// Why the leader refused a follower: logged, never sent.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// The key presented is in the revoked list.
    RevokedKey {
        /// Identity claimed.
        name: String,
        /// Key presented.
        key: PublicKey,
    },
    /// No allowed follower has this name.
    UnknownIdentity {
        /// Identity claimed.
        name: String,
    },
    /// Keyed mode, but no static key was proved (never from a completed
    /// Noise handshake; refused rather than judged without a key).
    NoKey {
        /// Identity claimed.
        name: String,
    },
    /// The name is allowed, but with another key.
    WrongKey {
        /// Identity claimed.
        name: String,
        /// Key presented.
        key: PublicKey,
    },
    /// The bit-reversal answer was wrong.
    BadPuzzle {
        /// Identity claimed.
        name: String,
    },
}

impl core::fmt::Display for Refusal {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Refusal::RevokedKey { name, key } => {
                write!(f, "revoked key {key} presented as {name:?}")
            }
            Refusal::UnknownIdentity { name } => write!(f, "unknown identity {name:?}"),
            Refusal::NoKey { name } => write!(f, "{name:?} proved no static key in keyed mode"),
            Refusal::WrongKey { name, key } => write!(
                f,
                "identity {name:?} presented key {key}, which is not the key configured for it"
            ),
            Refusal::BadPuzzle { name } => write!(f, "wrong bit-reversal answer from {name:?}"),
        }
    }
}

impl Followers {
    /// The verdict on a follower that claimed `name`, proved `key` in the
    /// Noise handshake (`None` in puzzle-only mode) and answered `answer` to
    /// `challenge`: checked in this order, the first failure is the verdict.
    /// The key must be exactly the entry's (`None` only against a keyless
    /// puzzle-only entry).
    ///
    /// # Errors
    /// The [`Refusal`], for the log.
    pub fn judge(
        &self,
        name: &str,
        key: Option<PublicKey>,
        challenge: u64,
        answer: u64,
    ) -> Result<(), Refusal> {
        let name_s = || name.to_string();
        if let Some(k) = key {
            if self.revoked.contains(&k) {
                return Err(Refusal::RevokedKey {
                    name: name_s(),
                    key: k,
                });
            }
        }
        let Some(entry) = self.allowed.iter().find(|f| f.name == name) else {
            return Err(Refusal::UnknownIdentity { name: name_s() });
        };
        // Exactly the configured key: in puzzle-only mode both are `None`;
        // in keyed mode a missing proof is refused, never waved through.
        if entry.key != key {
            return Err(match key {
                Some(k) => Refusal::WrongKey {
                    name: name_s(),
                    key: k,
                },
                None => Refusal::NoKey { name: name_s() },
            });
        }
        if answer != puzzle_answer(challenge) {
            return Err(Refusal::BadPuzzle { name: name_s() });
        }
        Ok(())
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
    fn verdicts_name_what_failed() {
        let (a, b, c) = (PublicKey([1; 32]), PublicKey([2; 32]), PublicKey([3; 32]));
        let t = Followers {
            allowed: vec![
                Follower {
                    name: "arm-1".into(),
                    key: Some(a),
                },
                Follower {
                    name: "arm-2".into(),
                    key: Some(b),
                },
            ],
            revoked: vec![c],
        };
        let ok = puzzle_answer(7);
        assert_eq!(t.judge("arm-1", Some(a), 7, ok), Ok(()));
        assert!(matches!(
            t.judge("arm-1", Some(c), 7, ok),
            Err(Refusal::RevokedKey { .. })
        ));
        assert!(matches!(
            t.judge("arm-9", Some(a), 7, ok),
            Err(Refusal::UnknownIdentity { .. })
        ));
        assert!(matches!(
            t.judge("arm-1", Some(b), 7, ok),
            Err(Refusal::WrongKey { .. })
        ));
        assert!(matches!(
            t.judge("arm-1", Some(a), 7, 7),
            Err(Refusal::BadPuzzle { .. })
        ));
        assert!(
            matches!(t.judge("arm-1", None, 7, ok), Err(Refusal::NoKey { .. })),
            "keyed entry, no key proved"
        );
        // revoking arm-2's key does not touch arm-1
        let mut t2 = t.clone();
        t2.revoked.push(b);
        assert_eq!(t2.judge("arm-1", Some(a), 7, ok), Ok(()));
        assert!(t2.judge("arm-2", Some(b), 7, ok).is_err());
    }
}
