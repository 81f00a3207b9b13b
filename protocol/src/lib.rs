//! The teleop wire protocol, sans-IO.
//!
//! This crate parses and builds frames and runs the handshake and the session
//! and safety state machine from events and an explicit `now` (microseconds on
//! the caller's monotonic clock). It opens no sockets and reads no clock; the
//! daemons own both. `PROTOCOL.md` beside this crate specifies the bytes.
//!
//! The procedure is that of 000 §4.1: the follower (client) connects to the
//! leader (server); the leader requests the follower's identity, checks it,
//! sends a random puzzle and authorises the session only if the follower answers
//! with the puzzle's bits reversed. Beyond the paper, both sides then prove
//! knowledge of a pre-shared key by mutual HMAC-SHA256 challenge-response, and
//! every later frame carries a sequence number and a MAC under a session key
//! derived from both sides' nonces.

pub mod auth;
pub mod error;
pub mod frame;
pub mod message;
pub mod params;
pub mod safety;
pub mod session;
pub mod validity;

pub use error::{CloseCode, ProtocolError};
pub use message::{FollowerState, LeaderState, Message};

/// Protocol version exchanged first; a mismatch closes with [`CloseCode::VersionMismatch`].
pub const PROTOCOL_VERSION: u16 = 2;
