//! Errors and close codes.

use serde::{Deserialize, Serialize};

/// Why a connection was closed or a session faulted; sent in `Close` and
/// `Shutdown` messages as its postcard enum index (a varint; one byte for
/// every code there is).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum CloseCode {
    /// Graceful stop by the operator.
    Normal = 0,
    /// The peer speaks another protocol version.
    VersionMismatch = 1,
    /// The peer's role, authentication mode or session parameters do not match ours.
    ConfigMismatch = 2,
    /// The follower is not admitted: unknown identity, revoked key, a key that
    /// is not the one configured for its identity, or a wrong puzzle answer.
    /// One code for all, sent at the same step, so a prober learns nothing;
    /// the leader's log says which.
    Refused = 3,
    /// A Noise handshake message did not verify: the leader does not hold the
    /// key the follower pinned, or a Hello was altered in transit.
    HandshakeFailed = 4,
    /// A frame could not be decoded, or arrived out of order in the handshake.
    ProtocolViolation = 5,
    /// Too many frames failed their tag or sequence check.
    TooManyRejected = 6,
    /// No valid frame within the watchdog period.
    Watchdog = 7,
    /// A variable was non-finite or out of range too many times in a row.
    InvalidData = 8,
    /// The local control loop failed (panic or deadline overruns).
    ControlFailure = 9,
    /// The leader already serves a follower (sent only to an authenticated one).
    Busy = 10,
}

impl CloseCode {
    /// Every code, in wire order (the index is the discriminant).
    pub const ALL: [CloseCode; 11] = [
        CloseCode::Normal,
        CloseCode::VersionMismatch,
        CloseCode::ConfigMismatch,
        CloseCode::Refused,
        CloseCode::HandshakeFailed,
        CloseCode::ProtocolViolation,
        CloseCode::TooManyRejected,
        CloseCode::Watchdog,
        CloseCode::InvalidData,
        CloseCode::ControlFailure,
        CloseCode::Busy,
    ];

    /// The code with this discriminant.
    pub fn from_u8(n: u8) -> Option<Self> {
        Self::ALL.get(usize::from(n)).copied()
    }

    /// What the code means, in one sentence, for either side.
    pub fn meaning(self) -> &'static str {
        match self {
            CloseCode::Normal => "the session ended normally",
            CloseCode::VersionMismatch => "the two sides speak different protocol versions",
            CloseCode::ConfigMismatch => {
                "the two sides are configured differently (role, link.auth or a session parameter)"
            }
            CloseCode::Refused => {
                "the leader did not admit the follower (identity, key or puzzle answer)"
            }
            CloseCode::HandshakeFailed => "the Noise handshake failed (a message did not verify)",
            CloseCode::ProtocolViolation => {
                "a message was unexpected or undecodable, or the handshake timed out"
            }
            CloseCode::TooManyRejected => "too many frames in a row failed their checks",
            CloseCode::Watchdog => "no valid frame arrived within the watchdog period",
            CloseCode::InvalidData => {
                "states were out of range too often (the partner's as received, or the closing side's own, not sent)"
            }
            CloseCode::ControlFailure => "the sender's control loop failed",
            CloseCode::Busy => "the leader already serves another follower",
        }
    }
}

/// Errors of the protocol layer; `Copy`, no allocation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ProtocolError {
    /// A length prefix announced more than [`crate::frame::MAX_PAYLOAD`] bytes.
    #[error("frame of {len} bytes exceeds the maximum of {max}")]
    FrameTooLarge {
        /// Announced length.
        len: u32,
        /// Maximum allowed.
        max: usize,
    },
    /// A zero-length frame.
    #[error("empty frame")]
    EmptyFrame,
    /// The payload is not a valid message.
    #[error("undecodable message")]
    Decode,
    /// The frame's authentication tag does not verify.
    #[error("authentication tag check failed")]
    BadMac,
    /// The frame's sequence number is not above the last accepted one (replay or reorder).
    #[error("sequence {got} not above {last}")]
    Replay {
        /// Received sequence number.
        got: u64,
        /// Last accepted.
        last: u64,
    },
    /// The frame's sequence number skips ahead: on a stream transport frames
    /// were removed in transit (for example a `SwitchOff`). Closes at once.
    #[error("sequence {got} where {expected} was due: frames were removed in transit")]
    Gap {
        /// Received sequence number.
        got: u64,
        /// The one due (last accepted + 1).
        expected: u64,
    },
    /// A datagram whose nonce was already accepted: the network duplicated
    /// it, or someone replays it. Counted, not used, harmless.
    #[error("datagram {got} already received")]
    Duplicate {
        /// Its nonce.
        got: u64,
    },
    /// A datagram older than the replay window: a nonce so far below the
    /// newest accepted that it can no longer be told from a replay.
    #[error("datagram {got} older than the replay window (newest {newest})")]
    TooOld {
        /// Its nonce.
        got: u64,
        /// The newest nonce accepted.
        newest: u64,
    },
    /// A message that is not allowed in the current state.
    #[error("unexpected message in state {state}")]
    Unexpected {
        /// State name.
        state: &'static str,
    },
    /// A Noise handshake message did not verify.
    #[error("Noise handshake message did not verify")]
    Handshake,
    /// This direction has used its last sequence number (the stream's
    /// 2⁶³ − 1, a datagram's 2⁶⁴ − 2): the connection must close.
    #[error("sequence numbers exhausted")]
    SequenceExhausted,
    /// The connection was closed by the peer with this code.
    #[error("closed by peer: {0:?}")]
    Closed(CloseCode),
}
