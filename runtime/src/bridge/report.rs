//! What `GET /status` shows: the control thread's [`Status`] snapshot
//! rendered for the operator (degrees at this boundary, SI otherwise).

use super::{CartesianJoints, Passivity, Status};
use crate::gains::GainStatus;
use crate::stats::{LinkSummary, LoopSummary};
use serde::Serialize;
use teleop_protocol::message::Gains;

/// What `GET /status` returns.
#[derive(Debug, Clone, Serialize)]
pub struct StatusReport {
    /// `leader` or `follower`.
    pub side: &'static str,
    /// `green` or `red`.
    pub link: &'static str,
    /// Amplifiers powered.
    pub amplifiers: bool,
    /// A controlled stop is holding the pose before the amplifiers go off.
    pub holding: bool,
    /// Read pressed.
    pub read: bool,
    /// Teleoperation running.
    pub teleoperating: bool,
    /// In the alignment phase after Read (follower: moving to the leader's
    /// pose along the rate-limited path; leader: holding on its soft spring
    /// until the follower is aligned).
    pub aligning: bool,
    /// Latched fault, if any: the first cause, which stays until the
    /// operator switches on again.
    pub fault: Option<FaultReport>,
    /// The latest fault raised after the latched one, if another (a stall
    /// during the controlled stop, a panic): absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub latest_fault: Option<FaultReport>,
    /// Last station fault, if any.
    pub station_fault: Option<String>,
    /// Control loop statistics (µs).
    pub control_loop: LoopSummary,
    /// Log events the control thread had to drop (logger ring full).
    pub dropped_logs: u64,
    /// Link statistics.
    pub link_stats: LinkSummary,
    /// Joint values, angles in degrees.
    pub joints: JointsReport,
    /// Real-time set-up in effect (what was applied, what was refused).
    pub realtime: Option<crate::realtime::RealtimeReport>,
    /// How the link is secured (set at start).
    pub link_auth: Option<LinkAuth>,
    /// The MCAP recording, if `--record` was given.
    pub recording: Option<RecordingReport>,
    /// The run-time gains (`POST /gains`), on a side that takes changes.
    pub gains: Option<GainsReport>,
    /// The control thread: `starting` (no tick published yet), `running`
    /// (its snapshot advances), `stopped` (it finished), or `not answering`
    /// (its snapshot is a second behind the control clock: the thread died
    /// or hangs, and every other field here is as it last published it).
    pub control_thread: &'static str,
}

/// The gains as `/status` shows them (SI, as `[leader]`).
#[derive(Debug, Clone, Serialize)]
pub struct GainsReport {
    /// The values in use.
    pub current: GainValues,
    /// Where a change is going (the values in use without one).
    pub target: GainValues,
    /// Progress of the last change, 0 ..= 1 (1 without one).
    pub progress: f64,
    /// Ramp time of a change (ms).
    pub ramp_ms: u32,
    /// A change is ramping.
    pub ramping: bool,
    /// A proposal awaits the follower's answer (leader) or the leader's start (follower).
    pub pending: bool,
    /// Changes started in this session.
    pub changes: u32,
}

/// The four values per joint.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct GainValues {
    /// `k_f` (leader N·m per follower N·m).
    pub force_gain: [f64; 3],
    /// `J_d` (kg·m²).
    pub target_inertia: [f64; 3],
    /// `B_d` (N·m·s/rad).
    pub target_damping: [f64; 3],
    /// `K` (N·m/rad).
    pub target_stiffness: [f64; 3],
}

impl From<&Gains> for GainValues {
    fn from(g: &Gains) -> Self {
        Self {
            force_gain: g.force_gain,
            target_inertia: g.target_inertia,
            target_damping: g.target_damping,
            target_stiffness: g.target_stiffness,
        }
    }
}

impl From<&GainStatus> for GainsReport {
    fn from(g: &GainStatus) -> Self {
        Self {
            current: (&g.current).into(),
            target: (&g.target).into(),
            progress: g.progress,
            ramp_ms: g.ramp_ms,
            ramping: g.progress < 1.0,
            pending: g.pending,
            changes: g.changes,
        }
    }
}

/// The recording as `/status` shows it.
#[derive(Debug, Clone, Serialize)]
pub struct RecordingReport {
    /// The MCAP file.
    pub file: Option<String>,
    /// Records the control thread dropped because the writer's ring was full.
    pub dropped_records: u64,
}

/// How the link is secured, as `/status` shows it.
#[derive(Debug, Clone, Serialize)]
pub struct LinkAuth {
    /// `keyed` or `puzzle-only`.
    pub mode: &'static str,
    /// Whether the peer is authenticated by a key and the frames encrypted.
    pub authenticated: bool,
    /// This host's public key (keyed mode).
    pub public_key: Option<String>,
    /// The warning puzzle-only mode logs at every start.
    pub warning: Option<String>,
}

/// A fault as shown to the operator.
#[derive(Debug, Clone, Serialize)]
pub struct FaultReport {
    /// Human-readable cause.
    pub cause: String,
    /// When, on the daemon's clock (s since start).
    pub at_s: f64,
}

impl FaultReport {
    /// A fault raised at `t` (µs on the daemon's clock).
    fn of((f, t): (teleop_protocol::safety::Fault, u64)) -> Self {
        Self {
            cause: f.to_string(),
            at_s: t as f64 * 1e-6,
        }
    }
}

/// Joint values for display.
#[derive(Debug, Clone, Serialize)]
pub struct JointsReport {
    /// Positions (deg).
    pub positions_deg: [f64; 3],
    /// Actuator torque commands (N·m).
    pub command_nm: [f64; 3],
    /// τ̂_h (leader) or τ̂_e (follower) (N·m).
    pub estimated_torque_nm: [f64; 3],
    /// This side's positions minus the partner's latest received (deg).
    pub following_error_deg: [f64; 3],
    /// The partner's latest state as received, `None` without one.
    pub partner: Option<PartnerReport>,
    /// The scheme's passivity observer at this side's port (J).
    pub passivity: Option<Passivity>,
    /// The 6-DOF system's values (absent for the 3-DOF system).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cartesian: Option<CartesianJoints>,
}

/// [`Partner`] for display.
#[derive(Debug, Clone, Serialize)]
pub struct PartnerReport {
    /// The partner's positions (deg).
    pub positions_deg: [f64; 3],
    /// τ̂_h (from the leader) or τ̂_e (from the follower) (N·m).
    pub estimated_torque_nm: [f64; 3],
    /// The partner's amplifiers are on.
    pub amplifiers: bool,
    /// The partner has Read pressed.
    pub read: bool,
}

impl StatusReport {
    /// Render a snapshot.
    pub fn new(side: &'static str, s: &Status, link: LinkSummary) -> Self {
        Self {
            side,
            link: if s.link { "green" } else { "red" },
            amplifiers: s.amplifiers,
            holding: s.holding,
            read: s.read,
            teleoperating: s.teleoperating,
            aligning: s.aligning,
            fault: s.fault.map(FaultReport::of),
            latest_fault: s.latest_fault.map(FaultReport::of),
            station_fault: s.station_fault.map(|f| f.to_string()),
            control_loop: s.loop_stats,
            dropped_logs: s.dropped_logs,
            link_stats: link,
            joints: JointsReport {
                positions_deg: s.joints.positions.map(f64::to_degrees),
                command_nm: s.joints.command,
                estimated_torque_nm: s.joints.estimated_torque,
                following_error_deg: s.joints.following_error.map(f64::to_degrees),
                partner: s.joints.partner.map(|p| PartnerReport {
                    positions_deg: p.positions.map(f64::to_degrees),
                    estimated_torque_nm: p.estimated_torque,
                    amplifiers: p.amplifiers,
                    read: p.read,
                }),
                passivity: s.joints.passivity,
                cartesian: s.joints.cartesian,
            },
            realtime: None,
            link_auth: None,
            recording: s.dropped_records.map(|dropped_records| RecordingReport {
                file: None,
                dropped_records,
            }),
            gains: s.gains.as_ref().map(GainsReport::from),
            control_thread: match (s.finished, s.time_us) {
                (true, _) => "stopped",
                (false, 0) => "starting",
                (false, _) => "running",
            },
        }
    }
}
