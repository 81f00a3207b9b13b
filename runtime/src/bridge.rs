//! What crosses between the control thread and the rest of a daemon. All of
//! it travels through preallocated wait-free structures (`rtrb` rings and
//! `triple_buffer` snapshots): the control thread never blocks, locks or allocates.

use crate::gains::{GainRefusal, GainRequest, GainStatus, Proposal, Ramp};
use crate::stats::LoopSummary;
use serde::Serialize;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use teleop_protocol::message::{GainVerdict, Gains};
use teleop_protocol::safety::{Change, Fault, Refused};
use teleop_protocol::CloseCode;

mod report;
pub use report::{
    FaultReport, GainValues, GainsReport, JointsReport, LinkAuth, PartnerReport, RecordingReport,
    StatusReport,
};

/// The messages between the control thread and the network that must never
/// be dropped: flags beside the rings, set by one side and taken by the
/// other. A ring can be full; a flag cannot.
#[derive(Debug, Default)]
pub struct Signals {
    /// Network → control: a session ended. Set after the ring's
    /// [`Inbound::LinkDown`] (which carries the cause); the control thread
    /// powers down on it even when the ring dropped that event. The network
    /// waits for it to be taken before it reports a new session up.
    link_lost: AtomicBool,
    /// Control → network: close the session with this code (+1; 0 = none).
    close: AtomicU8,
    /// Control → network: tell the partner our operator switched off.
    switch_off: AtomicBool,
    /// Control → network: graceful stop: `Shutdown`, then `Close{Normal}`.
    shutdown: AtomicBool,
}

impl Signals {
    /// Network: a session ended.
    pub fn set_link_lost(&self) {
        self.link_lost.store(true, Ordering::SeqCst);
    }
    /// Control: take the link-lost flag.
    pub fn take_link_lost(&self) -> bool {
        self.link_lost.swap(false, Ordering::SeqCst)
    }
    /// Network: whether the control thread has not yet taken a link loss.
    pub fn link_lost_pending(&self) -> bool {
        self.link_lost.load(Ordering::SeqCst)
    }
    /// Control: ask the network to close the session (the first code is kept).
    pub fn request_close(&self, code: CloseCode) {
        let _first_wins =
            self.close
                .compare_exchange(0, code as u8 + 1, Ordering::SeqCst, Ordering::SeqCst);
    }
    /// Network: take a close request.
    pub fn take_close(&self) -> Option<CloseCode> {
        match self.close.swap(0, Ordering::SeqCst) {
            0 => None,
            n => Some(close_code(n - 1)),
        }
    }
    /// Control: our operator switched off.
    pub fn request_switch_off(&self) {
        self.switch_off.store(true, Ordering::SeqCst);
    }
    /// Network: take a switch-off notice.
    pub fn take_switch_off(&self) -> bool {
        self.switch_off.swap(false, Ordering::SeqCst)
    }
    /// Control: graceful stop.
    pub fn request_shutdown(&self) {
        self.shutdown.store(true, Ordering::SeqCst);
    }
    /// Network: whether a graceful stop was asked for (not cleared).
    pub fn shutdown_requested(&self) -> bool {
        self.shutdown.load(Ordering::SeqCst)
    }
}

fn close_code(n: u8) -> CloseCode {
    CloseCode::from_u8(n).unwrap_or(CloseCode::ControlFailure)
}

/// Network → control.
#[derive(Debug, Clone, Copy)]
pub enum Inbound<R> {
    /// The session was authorised.
    LinkUp,
    /// The session ended.
    LinkDown(Fault),
    /// A valid state from the partner.
    Remote(R),
    /// The partner's operator switched off.
    PartnerSwitchOff,
    /// The partner announced a graceful stop.
    PartnerShutdown,
    /// Follower: the leader proposes a gain change (`PROTOCOL.md` §10).
    GainProposal(Proposal),
    /// Leader: the follower's answer to proposal `id`.
    GainAnswer {
        /// The proposal's number.
        id: u32,
        /// Accepted, or why not.
        verdict: GainVerdict,
    },
    /// Follower: the leader starts the accepted change `id` at its clock
    /// time `start_us`.
    GainStart {
        /// The proposal's number.
        id: u32,
        /// Start on the leader's clock (µs).
        start_us: u64,
    },
}

/// Control → network: this tick's state for the partner, and the gain
/// exchange (`PROTOCOL.md` §10). A full ring drops a state (the network is
/// not draining, so the state is stale anyway); the messages that must
/// arrive go through [`Signals`]. A gain message the ring refuses is never
/// acted on as if sent: the change is refused to the operator instead.
#[derive(Debug, Clone, Copy)]
pub enum Outbound<L> {
    /// This tick's state for the partner.
    State(L),
    /// Leader: propose a gain change.
    GainProposal(Proposal),
    /// Follower: answer proposal `id`.
    GainAnswer {
        /// The proposal's number.
        id: u32,
        /// Accepted, or why not.
        verdict: GainVerdict,
    },
    /// Leader: the accepted change `id` ramps from `start_us` (our clock).
    GainStart {
        /// The proposal's number.
        id: u32,
        /// Start on our clock (µs).
        start_us: u64,
    },
}

/// An operator action.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum OperatorCommand {
    /// SWITCH ON.
    SwitchOn,
    /// SWITCH OFF.
    SwitchOff,
    /// Read.
    Read,
    /// Change the gains (`POST /gains`, leader only); answered in
    /// [`Status::gains_ack`], not [`Status::ack`].
    Gains(GainRequest),
}

/// A numbered operator action (the number comes back in [`Status::ack`]).
#[derive(Debug, Clone, Copy)]
pub struct CommandRequest {
    /// Sequence number, > 0.
    pub seq: u64,
    /// The action.
    pub command: OperatorCommand,
    /// When it was given (µs, the control clock), if the giver knows the
    /// clock: an operator command older than [`COMMAND_EXPIRY_US`] when
    /// the control thread takes it (a stall, a busy loop) is refused, not
    /// carried out late, after its caller stopped waiting.
    pub issued_us: Option<u64>,
}

/// How old an operator command may be when the control thread takes it
/// (µs): less than the endpoint's wait for the answer (about 1 s), so a
/// caller that gave up never has its command carried out later.
pub const COMMAND_EXPIRY_US: u64 = 500_000;

/// Control → logger.
#[derive(Debug, Clone, Copy)]
pub enum LogEvent {
    /// A safety state change.
    Safety(Change),
    /// The station went to its safe state.
    Station(teleop_control::station::Fault),
    /// An operator command was refused.
    Refused(OperatorCommand, Refused),
    /// An operator command was carried out.
    Accepted(OperatorCommand),
    /// The control tick panicked.
    Panic,
    /// Deadline-miss streak reached its limit.
    Overrun {
        /// Consecutive misses.
        streak: u32,
    },
    /// One tick started later than the stall bound.
    Stall {
        /// Lateness (ms).
        ms: u32,
    },
    /// A controlled (category-1) stop finished; the amplifiers are now off.
    ControlledStopDone,
    /// The hardware (driver, e-stop, amplifier, encoders) faulted.
    Hardware(teleop_protocol::safety::HardwareFault),
    /// A run-time gain change (`PROTOCOL.md` §10).
    Gains(GainEvent),
}

/// What a run-time gain change did, for the log and the recording.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GainEvent {
    /// Leader: proposed to the follower.
    Proposed(Proposal),
    /// Follower: answered a proposal.
    Answered {
        /// The proposal's number.
        id: u32,
        /// The answer.
        verdict: GainVerdict,
    },
    /// The ramp started (both sides).
    Started(Ramp),
    /// The ramp reached its target.
    Finished {
        /// The proposal's number.
        id: u32,
        /// The values now in use.
        gains: Gains,
    },
    /// Leader: a request was refused (by the bounds, the session, or the follower).
    Refused(GainRefusal),
    /// Follower: a `GainStart` for a change it did not accept.
    NotAgreed {
        /// The `id` of the `GainStart`.
        id: u32,
    },
    /// A session started: the configured values are back in use.
    Reset(Gains),
}

/// Joint values shown in `/status` (SI).
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Joints {
    /// Encoder positions (rad).
    pub positions: [f64; 3],
    /// SPO velocity estimate `x̂2` (rad/s); 0 while the station is not running.
    pub velocities: [f64; 3],
    /// SPO perturbation estimate `ψ̂` of eq 18 of 000 (rad/s²).
    pub perturbation: [f64; 3],
    /// The perturbation estimate as torque `J ψ̂` with the nominal inertia (N·m).
    pub perturbation_torque: [f64; 3],
    /// Torque commanded to the actuators (N·m).
    pub command: [f64; 3],
    /// Leader: estimated operator torque τ̂_h; follower: estimated reaction torque τ̂_e (N·m).
    pub estimated_torque: [f64; 3],
    /// This side's encoder positions minus the partner's latest (rad); 0 without a partner.
    pub following_error: [f64; 3],
    /// The partner's latest valid state, `None` while the link is down or stale.
    pub partner: Option<Partner>,
    /// The scheme's passivity observer at this side's port.
    pub passivity: Option<Passivity>,
    /// The 6-DOF system's values (`robot = "crs-a465"`): then the 3-joint
    /// arrays above are zeros.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cartesian: Option<CartesianJoints>,
}

/// What `/status` shows of the 6-DOF system's sides (SI, own base frame).
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct CartesianJoints {
    /// Encoder angles (rad): the follower's six joints θ1..θ6 (the seventh
    /// zero), the leader's seven motors.
    pub joints: [f64; 7],
    /// The tool's (follower) or the handle's (leader) position (m).
    pub position: [f64; 3],
    /// Its orientation, a unit quaternion `[w, x, y, z]`.
    pub orientation: [f64; 4],
    /// Follower: the estimated wrench it sends; leader: the wrench last
    /// received (N, N·m).
    pub wrench: [f64; 6],
    /// The clutch is engaged (the leader: as the follower last reported).
    pub engaged: bool,
    /// The clutch button (the follower: as the leader last reported).
    pub button: bool,
    /// Follower: ticks on which no inverse-kinematics solution was
    /// feasible (the arm held its reference).
    pub no_solution_ticks: u64,
}

/// One side's time-domain passivity observer (Hannaford & Ryu), J.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Passivity {
    /// Observed energy `E_in,partner(t − T) − E_out,here(t)`: negative means
    /// the channel has given this side more than the partner put in. Under
    /// `wave`, `wave-integral` and `csm` the energies are the waves' (sent by
    /// the partner, used here), otherwise the devices' port energies.
    pub observed_j: f64,
    /// The lowest observed energy since start.
    pub lowest_j: f64,
    /// Energy this side's device has put into the channel.
    pub input_j: f64,
    /// Energy the channel has given this side's device.
    pub output_j: f64,
}

/// What this side last received from its partner (SI).
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Partner {
    /// The partner's encoder positions (rad).
    pub positions: [f64; 3],
    /// The partner's estimate: τ̂_h from the leader, τ̂_e from the follower (N·m).
    pub estimated_torque: [f64; 3],
    /// The partner's amplifiers are on.
    pub amplifiers: bool,
    /// The partner has Read pressed.
    pub read: bool,
}

/// Simulator ground truth, for the demo's report (not available on hardware).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Truth {
    /// Control-clock time (µs).
    pub time_us: u64,
    /// Whether teleoperation was running.
    pub teleoperating: bool,
    /// Where the operator's script stands (s of script time; leader only, 0 on the follower).
    pub script_time_s: f64,
    /// True joint angles (rad).
    pub positions: [f64; 3],
    /// Perturbation estimate as torque `J ψ̂` (N·m).
    pub perturbation_torque: [f64; 3],
    /// Estimated reaction torque (follower) (N·m).
    pub tau_e_hat: [f64; 3],
    /// True contact torque (follower) (N·m).
    pub tau_e: [f64; 3],
    /// Hand torque (leader) (N·m).
    pub tau_h: [f64; 3],
}

/// How many operator acknowledgements [`Status::acks`] keeps.
pub const ACKS: usize = 16;

/// Snapshot published by the control thread every tick.
#[derive(Debug, Clone, Copy, Default)]
pub struct Status {
    /// Control-clock time (µs).
    pub time_us: u64,
    /// Link green.
    pub link: bool,
    /// Amplifiers powered (by the operator's procedure).
    pub amplifiers: bool,
    /// A controlled stop is holding the pose, amplifiers still powered.
    pub holding: bool,
    /// Read pressed on this side.
    pub read: bool,
    /// Teleoperation running.
    pub teleoperating: bool,
    /// In the alignment phase after Read (follower: moving to the leader's
    /// pose; leader: holding on its spring until the follower is aligned).
    pub aligning: bool,
    /// Latched fault and when (µs).
    pub fault: Option<(Fault, u64)>,
    /// The latest fault and when (µs), if it came after the latched one
    /// and is not it (the latched cause is the first; this one the last).
    pub latest_fault: Option<(Fault, u64)>,
    /// Last station fault (sensor or command out of range).
    pub station_fault: Option<teleop_control::station::Fault>,
    /// Control loop statistics.
    pub loop_stats: LoopSummary,
    /// Log events dropped because the logger's ring was full.
    pub dropped_logs: u64,
    /// Recording records dropped because the recorder's ring was full
    /// (`None`: not recording).
    pub dropped_records: Option<u64>,
    /// Latest joint values.
    pub joints: Joints,
    /// Last operator command handled: its sequence number and outcome.
    pub ack: (u64, Option<Refused>),
    /// The last [`ACKS`] commands handled, command `seq` in slot
    /// `seq % ACKS`: each caller finds its own verdict even when several
    /// commands are handled in one tick (the newest alone would answer a
    /// refused command with a later one's success).
    pub acks: [(u64, Option<Refused>); ACKS],
    /// Last gain request settled (`POST /gains`): its sequence number and
    /// outcome; it may settle a round trip after later commands.
    pub gains_ack: (u64, Option<GainRefusal>),
    /// The last [`ACKS`] gain requests settled, request `seq` in slot
    /// `seq % ACKS`, as [`Status::acks`]: several settled in one tick (all
    /// expired after a stall, say) each keep their own verdict.
    pub gains_acks: [(u64, Option<GainRefusal>); ACKS],
    /// The run-time gains, on a side that takes changes.
    pub gains: Option<GainStatus>,
    /// The control thread has finished (stopped or failed).
    pub finished: bool,
}
