//! Errors and close codes.

use serde::{Deserialize, Serialize};

/// Why a connection was closed or a session faulted; sent in `Close` and
/// `Shutdown` messages as a `u8` (postcard enum index).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u8)]
pub enum CloseCode {
    /// Graceful stop by the operator.
    Normal = 0,
    /// The peer speaks another protocol version.
    VersionMismatch = 1,
    /// The peer's role or authentication mode does not match ours.
    ConfigMismatch = 2,
    /// The follower's identity is not allowed by the leader's configuration.
    UnknownIdentity = 3,
    /// The bit-reversal answer was wrong.
    BadPuzzle = 4,
    /// The pre-shared-key proof failed (wrong key).
    BadKey = 5,
    /// A frame could not be decoded or arrived out of sequence in the handshake.
    ProtocolViolation = 6,
    /// Too many frames failed their MAC or sequence check.
    TooManyRejected = 7,
    /// No valid frame within the watchdog period.
    Watchdog = 8,
    /// A variable was non-finite or out of range too many times in a row.
    InvalidData = 9,
    /// The local control loop failed (panic or deadline overruns).
    ControlFailure = 10,
    /// The leader already serves a follower.
    Busy = 11,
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
    /// The frame's MAC does not verify.
    #[error("MAC check failed")]
    BadMac,
    /// The frame's sequence number is not above the last accepted one (replay or reorder).
    #[error("sequence {got} not above {last}")]
    Replay {
        /// Received sequence number.
        got: u64,
        /// Last accepted.
        last: u64,
    },
    /// A message that is not allowed in the current state.
    #[error("unexpected message in state {state}")]
    Unexpected {
        /// State name.
        state: &'static str,
    },
    /// The connection was closed by the peer with this code.
    #[error("closed by peer: {0:?}")]
    Closed(CloseCode),
}
