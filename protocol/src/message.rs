//! Messages, encoded with postcard 1.x (see `PROTOCOL.md`).

use crate::error::CloseCode;
use crate::params::SessionParameters;
use serde::{Deserialize, Serialize};

/// Which side a peer is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Role {
    /// The leader (TCP server, operator's device).
    Leader,
    /// The follower (TCP client, the manipulator).
    Follower,
}

/// How the session is authenticated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum AuthMode {
    /// A Noise IK channel with per-identity static keys, then identity and
    /// puzzle inside it; every later frame encrypted and authenticated.
    Keyed,
    /// Identity and puzzle only, as in 000, all in the clear: no channel.
    /// Both sides must set it; logged as a warning.
    PuzzleOnly,
}

/// Maximum identity length (bytes).
pub const MAX_IDENTITY: usize = 64;

/// Whether `name` is a valid identity (`PROTOCOL.md` §2): 1 to
/// [`MAX_IDENTITY`] bytes, each an ASCII letter, digit, `-`, `_` or `.`.
/// The decoder refuses any other `Identity`, and the configuration and
/// `teleop keygen` any other name.
pub fn valid_identity(name: &str) -> bool {
    (1..=MAX_IDENTITY).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'))
}

/// Why a name is not an identity, for error messages.
pub const IDENTITY_RULE: &str =
    "an identity is 1 to 64 characters, each an ASCII letter, digit, '-', '_' or '.'";

/// The bilateral scheme's data in every state frame (`PROTOCOL.md` §2): a
/// superset of what the schemes exchange; each uses its part and sends the
/// rest as zero.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SchemeData {
    /// The sender's tick number, from 1; 0 = not to be used (sent while the
    /// sender is not running its scheme). The CSM time index.
    pub index: u64,
    /// The follower's velocity as its scheme uses it (rad/s); the leader
    /// sends zeros (its velocity is `LeaderState::velocities`).
    pub velocity: [f64; 3],
    /// Wave data: the filtered wave `u` (√W) under `wave`, its integral
    /// (√W·s) under `wave-integral`, the sum of waves (√W) under `csm`.
    pub wave: [f64; 3],
    /// The integral of `½u²` (J) under `wave-integral`, ≥ 0.
    pub wave_energy: [f64; 3],
    /// Energy the sender has put into the channel (J), ≥ 0: the partner's
    /// passivity observer's input. Under `wave`, `wave-integral` and `csm`
    /// the energy `∫½uᵀu dt` of the waves sent, otherwise what the sender's
    /// device put in through its port.
    pub energy_in: f64,
    /// Model-mediated contact model per joint (follower; the leader sends
    /// zeros): stiffness (N·m/rad), ≥ 0.
    pub contact_stiffness: [f64; 3],
    /// Contact surface position (rad).
    pub contact_surface: [f64; 3],
    /// Side of the contact: +1 met moving in +q, −1 in −q, 0 no contact.
    pub contact_side: [i8; 3],
}

/// What the leader sends each tick (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LeaderState {
    /// Leader's clock at sending (µs), echoed by the follower for the round trip.
    pub time_us: u64,
    /// Echo of the latest [`FollowerState::time_us`] received (µs; 0 = none yet).
    pub echo_time_us: u64,
    /// How long the sender held that echo between receiving it and sending
    /// this frame (µs), stamped by its network layer: the partner's round trip
    /// is `now − echo_time_us − echo_delay_us`, the network path alone.
    pub echo_delay_us: u32,
    /// Joint positions (rad).
    pub positions: [f64; 3],
    /// Joint velocity estimates (rad/s).
    pub velocities: [f64; 3],
    /// Estimated operator torque τ̂_h (N·m).
    pub operator_torque: [f64; 3],
    /// Leader amplifiers are on.
    pub amplifiers: bool,
    /// Read has been pressed on the leader.
    pub read: bool,
    /// The scheme's data.
    pub scheme: SchemeData,
}

/// What the follower sends each tick (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FollowerState {
    /// Follower's clock at sending (µs), echoed by the leader for the round trip.
    pub time_us: u64,
    /// Echo of the latest [`LeaderState::time_us`] received (µs; 0 = none yet).
    pub echo_time_us: u64,
    /// As [`LeaderState::echo_delay_us`].
    pub echo_delay_us: u32,
    /// Joint positions (rad).
    pub positions: [f64; 3],
    /// Perturbation estimates ψ̂ (rad/s²).
    pub perturbation: [f64; 3],
    /// Reaction torque the leader reflects (N·m): the estimate τ̂_e, or
    /// under `kfb` the force/torque sensor's reading.
    pub reaction_torque: [f64; 3],
    /// Follower amplifiers are on.
    pub amplifiers: bool,
    /// Read has been pressed on the follower.
    pub read: bool,
    /// The scheme's data.
    pub scheme: SchemeData,
}

/// A Noise handshake message: its bytes, encoded as a postcard byte string
/// (varint length, then the bytes). Decoding never allocates more than the
/// frame holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NoiseBytes(pub Vec<u8>);

impl Serialize for NoiseBytes {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(&self.0)
    }
}

impl<'de> Deserialize<'de> for NoiseBytes {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = NoiseBytes;
            fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str("a Noise handshake message")
            }
            fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<NoiseBytes, E> {
                Ok(NoiseBytes(v.to_vec()))
            }
        }
        d.deserialize_bytes(V)
    }
}

/// Every message of the protocol. The variant order is the wire discriminant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Message {
    /// 0: first message of each side, in the clear.
    Hello {
        /// [`crate::PROTOCOL_VERSION`].
        version: u16,
        /// Sender's role.
        role: Role,
        /// Sender's authentication mode.
        auth: AuthMode,
    },
    /// 1: a Noise handshake message (keyed mode), in the clear.
    Handshake {
        /// Noise message bytes.
        noise: NoiseBytes,
    },
    /// 2: leader asks for the follower's identity.
    IdentityRequest,
    /// 3: follower's identity ([`valid_identity`]).
    Identity {
        /// Name.
        name: String,
    },
    /// 4: leader's random puzzle.
    Puzzle {
        /// Challenge.
        challenge: u64,
    },
    /// 5: follower's answer, `challenge.reverse_bits()`.
    PuzzleAnswer {
        /// Answer.
        answer: u64,
    },
    /// 6: the sender's session parameters and their digest.
    Parameters {
        /// The values, so a mismatch can name the key.
        parameters: SessionParameters,
        /// SHA-256 of the postcard encoding of `parameters`.
        digest: [u8; 32],
    },
    /// 7: the session is authorised.
    Authorised {
        /// Watchdog both sides apply (ms).
        watchdog_ms: u32,
    },
    /// 8: leader's tick data.
    LeaderState(LeaderState),
    /// 9: follower's tick data.
    FollowerState(FollowerState),
    /// 10: the operator switched the sender's amplifiers off; the receiver powers down too.
    SwitchOff,
    /// 11: graceful stop notice; the receiver powers down.
    Shutdown {
        /// Why.
        reason: CloseCode,
    },
    /// 12: the connection is being closed.
    Close {
        /// Why.
        code: CloseCode,
    },
}

impl Message {
    /// Encode into `buf`, returning the bytes used.
    ///
    /// # Errors
    /// If `buf` is too small.
    pub fn encode<'b>(&self, buf: &'b mut [u8]) -> Result<&'b mut [u8], crate::ProtocolError> {
        postcard::to_slice(self, buf).map_err(|_| crate::ProtocolError::Decode)
    }

    /// Decode exactly one message from `bytes` (no trailing bytes allowed).
    ///
    /// # Errors
    /// [`crate::ProtocolError::Decode`].
    pub fn decode(bytes: &[u8]) -> Result<Self, crate::ProtocolError> {
        match postcard::take_from_bytes::<Message>(bytes) {
            Ok((m, [])) => {
                if let Message::Identity { name } = &m {
                    if !valid_identity(name) {
                        return Err(crate::ProtocolError::Decode);
                    }
                }
                Ok(m)
            }
            _ => Err(crate::ProtocolError::Decode),
        }
    }
}
