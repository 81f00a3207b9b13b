//! Why a `POST /gains` was not carried out, and how the operator is told.

use super::ANSWER_TIMEOUT_US;
use crate::config::OutOfBounds;
use teleop_protocol::message::GainVerdict;

/// Why a `POST /gains` was not carried out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GainRefusal {
    /// A value is outside this side's bounds.
    OutOfBounds(OutOfBounds),
    /// No authorised session: the follower must agree to a change.
    LinkDown,
    /// A change is still being agreed or ramping.
    Busy {
        /// Ramp progress, 0 ..= 1 (0 while the follower's answer is awaited).
        progress: f64,
    },
    /// The follower refused the proposal.
    Follower(GainVerdict),
    /// The follower did not answer within [`ANSWER_TIMEOUT_US`].
    NoAnswer,
    /// The network is not taking messages (its ring is full).
    NetworkBusy,
    /// Asked of the follower: only the leader's operator changes the gains.
    NotLeader,
    /// The request waited longer than [`crate::bridge::COMMAND_EXPIRY_US`]
    /// for the control thread (a stall): not proposed, as other late
    /// commands are not carried out.
    Expired,
}

impl GainRefusal {
    /// Whether the request itself is at fault (HTTP 422) rather than the
    /// state of the session (HTTP 409).
    pub fn is_bad_request(&self) -> bool {
        matches!(self, GainRefusal::OutOfBounds(_))
    }
}

impl core::fmt::Display for GainRefusal {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            GainRefusal::OutOfBounds(e) => write!(f, "{e}"),
            GainRefusal::LinkDown => write!(
                f,
                "the link is not up: a change needs the follower's agreement (PROTOCOL.md §10)"
            ),
            GainRefusal::Busy { progress } => write!(
                f,
                "a change is in progress ({:.0} % ramped): wait for it to finish",
                progress * 100.0
            ),
            GainRefusal::Follower(v) => write!(f, "the follower refused: {v}"),
            GainRefusal::NoAnswer => write!(
                f,
                "the follower did not answer within {} ms: nothing changed",
                ANSWER_TIMEOUT_US / 1000
            ),
            GainRefusal::NetworkBusy => {
                write!(f, "the network is not taking messages: nothing changed")
            }
            GainRefusal::NotLeader => write!(
                f,
                "the gains are changed on the leader (POST /gains there); the follower applies what the session agrees"
            ),
            GainRefusal::Expired => write!(
                f,
                "the request waited over {:.1} s for the control thread (a stall or a busy loop): not proposed; ask again",
                crate::bridge::COMMAND_EXPIRY_US as f64 * 1e-6
            ),
        }
    }
}
