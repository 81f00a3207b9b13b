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

/// The leader's gains that a run-time change moves (`PROTOCOL.md` §10):
/// the force-reflection gain and the target impedance of eq 38 of 000, the
/// values the follower's feed-forward of eq 41 uses (SI, per joint).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// Force-reflection gain `k_f` (leader N·m per follower N·m).
    pub force_gain: [f64; 3],
    /// Target inertia `J_d` (kg·m²).
    pub target_inertia: [f64; 3],
    /// Target damping `B_d` (N·m·s/rad).
    pub target_damping: [f64; 3],
    /// Target stiffness `K` (N·m/rad).
    pub target_stiffness: [f64; 3],
}

/// The configuration keys of [`Gains`]' fields, in their order (the `key`
/// of [`GainVerdict::OutOfBounds`]).
pub const GAIN_KEYS: [&str; 4] = [
    "leader.force_gain",
    "leader.target_inertia",
    "leader.target_damping",
    "leader.target_stiffness",
];

impl Gains {
    /// The four fields in [`GAIN_KEYS`] order.
    pub fn fields(&self) -> [&[f64; 3]; 4] {
        [
            &self.force_gain,
            &self.target_inertia,
            &self.target_damping,
            &self.target_stiffness,
        ]
    }

    /// The linear blend `self + s (to − self)` of every value, `s` in
    /// `[0, 1]` (`PROTOCOL.md` §10.3); `s` = 1 gives `to` exactly.
    pub fn blend(&self, to: &Gains, s: f64) -> Gains {
        if s >= 1.0 {
            return *to;
        }
        let s = s.max(0.0);
        let mix = |a: &[f64; 3], b: &[f64; 3]| [0, 1, 2].map(|j| a[j] + s * (b[j] - a[j]));
        Gains {
            force_gain: mix(&self.force_gain, &to.force_gain),
            target_inertia: mix(&self.target_inertia, &to.target_inertia),
            target_damping: mix(&self.target_damping, &to.target_damping),
            target_stiffness: mix(&self.target_stiffness, &to.target_stiffness),
        }
    }
}

/// The follower's answer to a [`Message::GainProposal`] (`PROTOCOL.md` §10.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GainVerdict {
    /// 0: accepted; the follower waits for the `GainStart`.
    Accepted,
    /// 1: a change is still ramping on the follower.
    Busy,
    /// 2: a value is outside the follower's `[gains]` bounds (or not finite).
    OutOfBounds {
        /// Which field ([`GAIN_KEYS`] index).
        key: u8,
        /// Joint index.
        joint: u8,
    },
    /// 3: `from` is not what the follower uses now: the sides disagree already.
    Disagree,
    /// 4: `ramp_ms` differs from the follower's `gains.ramp_ms`.
    RampDiffers,
}

impl core::fmt::Display for GainVerdict {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            GainVerdict::Accepted => write!(f, "accepted"),
            GainVerdict::Busy => write!(f, "a change is still ramping on the follower"),
            GainVerdict::OutOfBounds { key, joint } => write!(
                f,
                "`{}`[{joint}] is outside the follower's bounds (its [gains] section)",
                GAIN_KEYS
                    .get(usize::from(key))
                    .copied()
                    .unwrap_or("unknown key")
            ),
            GainVerdict::Disagree => write!(
                f,
                "the follower's current gains differ from the leader's (the sides disagree)"
            ),
            GainVerdict::RampDiffers => write!(
                f,
                "the follower's `gains.ramp_ms` differs from the leader's"
            ),
        }
    }
}

/// What the twin-pantograph leader sends each tick in a session of 001's
/// 6-DOF system (`PROTOCOL.md` §2.2; SI units, the master's base frame):
/// 001 Figures 4.2/4.5's pose, twist and clutch button, and the encoders.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CartesianLeaderState {
    /// As [`LeaderState::time_us`].
    pub time_us: u64,
    /// As [`LeaderState::echo_time_us`].
    pub echo_time_us: u64,
    /// As [`LeaderState::echo_delay_us`].
    pub echo_delay_us: u32,
    /// The master's tick number, from 1, while it runs its law; 0 while not.
    pub index: u64,
    /// The handle's position `O8` (m).
    pub position: [f64; 3],
    /// The handle's orientation, a unit quaternion `[w, x, y, z]`.
    pub orientation: [f64; 4],
    /// The handle's twist `[v; ω]` (m/s, rad/s).
    pub twist: [f64; 6],
    /// The clutch push-button on the handle is pressed.
    pub button: bool,
    /// The seven motors' encoder angles (rad).
    pub joints: [f64; 7],
    /// Leader amplifiers are on.
    pub amplifiers: bool,
    /// Read has been pressed on the leader.
    pub read: bool,
}

/// What the CRS A465 follower sends each tick in a session of 001's 6-DOF
/// system (`PROTOCOL.md` §2.2; SI units, the robot's base frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CartesianFollowerState {
    /// As [`FollowerState::time_us`].
    pub time_us: u64,
    /// As [`FollowerState::echo_time_us`].
    pub echo_time_us: u64,
    /// As [`FollowerState::echo_delay_us`].
    pub echo_delay_us: u32,
    /// The slave's tick number, from 1, while it runs its law; 0 while not.
    pub index: u64,
    /// The wrench on the tool to reflect `[f; m]` (N, N·m): the estimate
    /// `−J^{−T} τ̂_e`; zeros while not engaged.
    pub wrench: [f64; 6],
    /// The slave follows the master (clutch engaged).
    pub engaged: bool,
    /// The six joints' encoder angles (rad).
    pub joints: [f64; 6],
    /// The observer's reaction-torque estimate `τ̂_e` per joint (N·m).
    pub reaction_torque: [f64; 6],
    /// Follower amplifiers are on.
    pub amplifiers: bool,
    /// Read has been pressed on the follower.
    pub read: bool,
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
    /// 13: leader → follower: a run-time change of the gains (`PROTOCOL.md` §10).
    GainProposal {
        /// The change's number, from 1, one more per proposal in the session.
        id: u32,
        /// The ramp's duration (ms).
        ramp_ms: u32,
        /// The values the leader uses now, where the ramp starts.
        from: Gains,
        /// The values the ramp ends at.
        to: Gains,
    },
    /// 14: follower → leader: the answer to proposal `id`.
    GainAnswer {
        /// The proposal's `id`.
        id: u32,
        /// Accepted, or why not.
        verdict: GainVerdict,
    },
    /// 15: leader → follower: the accepted change `id` ramps from the
    /// leader's clock time `start_us` (the clock of `LeaderState::time_us`).
    GainStart {
        /// The accepted proposal's `id`.
        id: u32,
        /// The ramp's start on the leader's clock (µs).
        start_us: u64,
    },
    /// 16: the twin-pantograph leader's tick data (system 1, §2.2).
    CartesianLeaderState(CartesianLeaderState),
    /// 17: the CRS A465 follower's tick data (system 1, §2.2).
    CartesianFollowerState(CartesianFollowerState),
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
