//! What the control thread drives: one side's hardware and controller
//! behind [`Side`], told what to do each tick ([`Mode`], [`TickInput`]).

use crate::bridge::{Joints, Truth};
use crate::config::GainBounds;
use std::time::Duration;
use teleop_control::error::ControlError;
use teleop_protocol::message::Gains;
use teleop_protocol::safety::{HardwareFault, Refused, Side as SafetySide};

/// What a side's hardware does this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Safe state: zero torque, valves centred.
    Off,
    /// Follow the partner.
    Teleoperate,
    /// Controlled stop (category 1): hold the pose of the first `Hold` tick
    /// under control; the amplifiers go off when the hold time is over.
    Hold,
    /// Alignment after Read (`teleop_control::align`): the follower moves to
    /// the leader's pose along a rate-limited path, the leader holds with a
    /// soft spring about the pose of the first `Align` tick.
    Align,
}

/// One side's hardware and controller as the control thread drives them.
pub trait Side: Send + 'static {
    /// State sent to the partner each tick.
    type Local: Copy + Send + 'static;
    /// State received from the partner.
    type Remote: Copy + Send + 'static;
    /// Which side.
    const SIDE: SafetySide;

    /// `(amplifiers, read)` the partner reports in its state.
    fn partner_flags(remote: &Self::Remote) -> (bool, bool);
    /// Our own timestamp that the partner's state echoes and how long the
    /// partner held it (µs), for the round trip the recording keeps; `None`
    /// if it echoes nothing.
    fn echo(_remote: &Self::Remote) -> Option<(u64, u64)> {
        None
    }
    /// The partner's clock when it sent this state (its `time_us`, µs;
    /// PROTOCOL.md §2), by which a state reordered behind a newer one is
    /// known (§9.4); `None` if the state carries no time.
    fn sent_us(_remote: &Self::Remote) -> Option<u64> {
        None
    }
    /// Power the amplifiers.
    fn set_amplifiers(&mut self, on: bool);
    /// Teleoperation starts (`true`: restart the observers) or stops.
    fn set_teleoperation(&mut self, on: bool);
    /// The link came up: a new session, whose partner numbers its scheme
    /// packets and accumulates its channel state from the start again
    /// (PROTOCOL.md §2.1).
    fn new_session(&mut self) {}
    /// How long a category-1 stop holds the pose before the amplifiers go off
    /// (zero: this side always stops in category 0).
    fn controlled_stop(&self) -> Duration {
        Duration::ZERO
    }
    /// Extra conditions for Read on this side.
    ///
    /// # Errors
    /// The reason it is refused.
    fn check_read(&self, remote: Option<&Self::Remote>) -> Result<(), Refused>;
    /// Take the hardware's newest readings and check its condition (a
    /// driver that answers, e-stop released, amplifier ready, encoders
    /// sane), at the start of every tick; a simulated plant is always fine.
    ///
    /// # Errors
    /// What is wrong; the control thread powers down on it (category 0).
    fn poll_hardware(&mut self) -> Result<(), HardwareFault> {
        Ok(())
    }
    /// One control period. `dt` (s) is the step the controller integrates
    /// (the measured period, clamped to what its observers tolerate);
    /// `elapsed` (s) is the true time since the previous tick, by which a
    /// simulated plant advances. `flags` = this side's (amplifiers, read) to report.
    ///
    /// # Errors
    /// The station's fault; the station has already written its safe command.
    fn tick(
        &mut self,
        remote: Option<&Self::Remote>,
        tick: TickInput,
    ) -> Result<Self::Local, teleop_control::station::Fault>;
    /// Whether the last [`Mode::Align`] tick found the follower within the
    /// tolerance of the leader (the control thread then starts
    /// teleoperation); a side without an alignment phase is always aligned.
    fn aligned(&self) -> bool {
        true
    }
    /// The bounds of run-time gain changes and the configured gains, on a
    /// side whose controller takes them (`PROTOCOL.md` §10); `None`: it
    /// refuses every change.
    fn gains(&self) -> Option<(GainBounds, Gains)> {
        None
    }
    /// Use the gains `g` from this tick on (a step of a ramp).
    ///
    /// # Errors
    /// A value the controller cannot use (the control thread powers down).
    fn set_gains(&mut self, _g: &Gains) -> Result<(), ControlError> {
        Ok(())
    }
    /// Write the safe command whatever state the controller is in (after a panic).
    fn emergency_stop(&mut self);
    /// Latest joint values for `/status`.
    fn joints(&self) -> Joints;
    /// Simulator ground truth, if the backend has one.
    fn truth(&self) -> Option<Truth>;
}

/// What [`Side::tick`] is told.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickInput {
    /// What to do.
    pub mode: Mode,
    /// This side's (amplifiers, read), for its state.
    pub flags: (bool, bool),
    /// Control-clock time (µs).
    pub now_us: u64,
    /// Controller step (s).
    pub dt: f64,
    /// True time since the previous tick (s).
    pub elapsed: f64,
}
