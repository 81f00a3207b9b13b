//! MCAP recordings of a run (RECORDING.md): what the control thread hands
//! over each tick ([`Record`], fixed size, through a wait-free `rtrb` ring),
//! and the writer thread that turns it into JSON messages on the channels of
//! RECORDING.md, finishing a chunk at least every [`FLUSH_EVERY`] so that a
//! process killed at any moment leaves a file readable up to its last chunk.
//!
//! The control thread never blocks on the recording: a full ring drops the
//! record and counts it ([`crate::bridge::Status::dropped_records`]).

mod channels;
mod writer;

pub use channels::{event_json, side_name, Channel, CHANNELS};
pub use writer::{ring, Recorder, RecorderError, SessionInfo, Source};

use crate::bridge::{Joints, LogEvent, Truth};
use std::time::Duration;
use teleop_protocol::safety::Fault;

/// The longest a finished record waits in the writer before it is in a
/// finished chunk on disk (the writer finishes a chunk this often).
pub const FLUSH_EVERY: Duration = Duration::from_millis(250);

/// Records one side's ring holds: 8 s of 1 kHz ticks, about 4 MB, allocated
/// once at start.
pub const RING_CAPACITY: usize = 8192;

/// One control tick as the recording keeps it (SI units).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TickRecord {
    /// Control-clock time (µs since the daemon's start).
    pub time_us: u64,
    /// The control loop's tick number (0 at start, no gaps).
    pub tick: u64,
    /// Link green.
    pub link: bool,
    /// Amplifiers powered by the operator's procedure.
    pub amplifiers: bool,
    /// A controlled stop holds the pose.
    pub holding: bool,
    /// Read pressed on this side.
    pub read: bool,
    /// Teleoperation running.
    pub teleoperating: bool,
    /// Latched fault.
    pub fault: Option<Fault>,
    /// Joint values of this tick.
    pub joints: Joints,
    /// How late the tick started after its deadline (µs).
    pub lateness_us: f64,
    /// Time since the previous tick started (µs).
    pub period_us: f64,
    /// Deadline misses so far.
    pub misses: u64,
    /// Ticks skipped after stalls so far.
    pub skipped: u64,
    /// Round trip measured at this tick from the partner's echo of our
    /// timestamp (µs); `None` when no new echo arrived.
    pub rtt_us: Option<f64>,
    /// Records dropped so far because this ring was full.
    pub dropped: u64,
    /// Simulator ground truth (simulated backends).
    pub truth: Option<Truth>,
    /// The run-time gains in use and the progress of the last change
    /// (0 ..= 1), on a side that takes changes (`POST /gains`).
    pub gains: Option<(teleop_protocol::message::Gains, f64)>,
}

/// What the control thread hands the writer.
// Boxing the tick would allocate on the control thread; the ring's slots are
// preallocated at the size of the largest variant either way.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
pub enum Record {
    /// One tick.
    Tick(TickRecord),
    /// An event of the control thread (operator commands, faults with their
    /// cause, link up and down), at control-clock time (µs).
    Event(u64, LogEvent),
}
