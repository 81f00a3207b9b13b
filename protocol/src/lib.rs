//! The teleop wire protocol, sans-IO.
//!
//! This crate parses and builds frames and runs the handshake and the session
//! and safety state machine from events and an explicit `now` (microseconds on
//! the caller's monotonic clock). It opens no sockets and reads no clock; the
//! daemons own both. `PROTOCOL.md` beside this crate specifies the bytes.
//!
//! The procedure is that of 000 §4.1 (the follower connects; the leader
//! requests its identity and authorises it only if it answers a random
//! puzzle with its bits reversed), run inside a Noise IK channel
//! (`Noise_IK_25519_ChaChaPoly_BLAKE2s`, crate `snow`): each side holds its
//! own static key, the follower pins the leader's, the leader lists its
//! followers' keys, both Hello messages are bound in the prologue, and every
//! frame after the handshake is encrypted and authenticated.

pub mod auth;
pub mod channel;
pub mod error;
pub mod frame;
pub mod keys;
pub mod message;
pub mod noise;
pub mod params;
pub mod safety;
pub mod session;
pub mod validity;

pub use error::{CloseCode, ProtocolError};
pub use message::{FollowerState, GainVerdict, Gains, LeaderState, Message, SchemeData};

/// Protocol version exchanged first; a mismatch closes with [`CloseCode::VersionMismatch`].
pub const PROTOCOL_VERSION: u16 = 6;
