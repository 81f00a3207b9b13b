//! The control thread of a daemon: absolute deadlines, the safety state
//! machine, the station tick, and the wait-free exchange with the network and
//! the operator endpoint.
//!
//! Per tick: take the hardware's readings and check it (a driver that
//! answers, e-stop released: [`Side::poll_hardware`]) → drain what the
//! network and the operator sent → apply it to the safety machine → check the loop's own timing and the partner's freshness →
//! power the amplifiers as it says → run the station (teleoperate, hold under
//! control, or safe state) → hand this tick's state to the network → publish
//! a status snapshot. A panic in the tick is caught: the amplifiers are
//! powered down, the cause latched, and the loop continues in the safe state
//! only.
//!
//! The pacing ([`Pacer`]) is apart from the step ([`Node::step`]), so tests
//! drive a node in simulated time with any lateness they want to inject.

mod gains;
mod inputs;
mod pacing;
mod publish;
mod side;

pub use pacing::{controller_step, Pacer, TickTime, Waker};
pub use side::{Mode, Side, TickInput};

use crate::bridge::{CommandRequest, Inbound, LogEvent, Outbound, Signals, Status, Truth};
use crate::gains::{GainRefusal, Retune};
use crate::record::Record;
use crate::stats::LoopStats;
use rtrb::{Consumer, Producer};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_protocol::safety::{Command, Fault, HardwareFault, Refused, Safety, StopCategory};
use teleop_protocol::CloseCode;

/// How [`Node::run`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// Asked to stop: powered down and the partner told.
    Stopped,
    /// A panic outside the tick's guard: safe command written, the partner
    /// told to shut down, the loop gone.
    Died,
}

/// Timing of the control loop.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    /// Control period.
    pub period: Duration,
    /// Lateness that counts as a deadline miss.
    pub miss_threshold: Duration,
    /// Consecutive misses that fault the loop.
    pub max_miss_streak: u32,
    /// A single tick later than this powers down (a freeze).
    pub max_stall: Duration,
    /// No new state from the partner for this long, while the link is up,
    /// powers down, whatever the network task reports.
    pub remote_timeout: Duration,
}

/// The control thread's ends of the exchange structures.
pub struct Ports<S: Side> {
    /// From the network.
    pub inbound: Consumer<Inbound<S::Remote>>,
    /// From the operator endpoint.
    pub commands: Consumer<CommandRequest>,
    /// To the network.
    pub outbound: Producer<Outbound<S::Local>>,
    /// Flags shared with the network that cannot be dropped.
    pub signals: Arc<Signals>,
    /// Wakes the network task after each state (none in tests without a network).
    pub wake: Option<Waker>,
    /// To the logger.
    pub log: Producer<LogEvent>,
    /// Status snapshot.
    pub status: triple_buffer::Input<Status>,
    /// Ground truth for reports (simulated backends).
    pub truth: Option<triple_buffer::Input<Truth>>,
    /// To the recording's writer thread (`--record`).
    pub record: Option<Producer<Record>>,
}

/// The control thread.
pub struct Node<S: Side> {
    side: S,
    safety: Safety,
    ports: Ports<S>,
    timing: Timing,
    remote: Option<S::Remote>,
    last_remote_us: u64,
    teleoperating: bool,
    hold_until_us: Option<u64>,
    station_fault: Option<teleop_control::station::Fault>,
    hardware: Option<HardwareFault>,
    ack: (u64, Option<Refused>),
    acks: [(u64, Option<Refused>); crate::bridge::ACKS],
    panicked: bool,
    /// A category-0 stop since teleoperation last started: no controlled
    /// stop may follow it (a link loss after it, our own close for a
    /// control failure coming back the next tick, is not the partner
    /// leaving a sound arm).
    stopped_at_once: bool,
    /// The latest fault and when it was raised (µs): a switch-on handled
    /// in that tick is refused
    /// ([`teleop_protocol::safety::Refused::FaultJustRaised`]), and
    /// `/status` shows it beside the latched (first) one.
    last_fault: Option<(Fault, u64)>,
    miss_streak: u32,
    stats: LoopStats,
    summary: crate::stats::LoopSummary,
    dropped_logs: u64,
    dropped_records: u64,
    ticks: u64,
    epoch: Instant,
    now_us: u64,
    last_echo_us: u64,
    /// The highest `time_us` of the partner's states taken in this session
    /// (µs of its clock; [`Side::sent_us`]).
    newest_remote_sent_us: u64,
    rtt_us: Option<f64>,
    last_tick: TickTime,
    /// Run-time gains (`PROTOCOL.md` §10), on a side that takes them.
    retune: Option<Retune>,
    /// The last gain request settled.
    gains_ack: (u64, Option<GainRefusal>),
    /// The last [`crate::bridge::ACKS`] settled, by sequence number.
    gains_acks: [(u64, Option<GainRefusal>); crate::bridge::ACKS],
    /// The leader clock time the gains were last evaluated at (µs).
    gains_time_us: u64,
}

impl<S: Side> Node<S> {
    /// A node; amplifiers are commanded off at once.
    pub fn new(mut side: S, ports: Ports<S>, timing: Timing, epoch: Instant) -> Self {
        side.set_amplifiers(false);
        let retune = side.gains().map(|(bounds, g)| Retune::new(bounds, g));
        Self {
            retune,
            gains_ack: (0, None),
            gains_acks: [(0, None); crate::bridge::ACKS],
            gains_time_us: 0,
            side,
            safety: Safety::new(S::SIDE),
            ports,
            timing,
            remote: None,
            last_remote_us: 0,
            teleoperating: false,
            hold_until_us: None,
            station_fault: None,
            hardware: None,
            ack: (0, None),
            acks: Default::default(),
            panicked: false,
            stopped_at_once: false,
            last_fault: None,
            miss_streak: 0,
            stats: LoopStats::default(),
            summary: crate::stats::LoopSummary::default(),
            dropped_logs: 0,
            dropped_records: 0,
            ticks: 0,
            epoch,
            now_us: 0,
            last_echo_us: 0,
            newest_remote_sent_us: 0,
            rtt_us: None,
            last_tick: TickTime {
                late: Duration::ZERO,
                elapsed: Duration::ZERO,
                skipped: 0,
            },
        }
    }

    /// Run until `stop` is set, then power down, tell the partner, and
    /// return [`Ended::Stopped`]. A panic outside the tick's own guard (on
    /// the path after a panic, or while publishing) ends the loop at once:
    /// the safe command is written, the partner gets the shutdown notice
    /// (and powers down), and it returns [`Ended::Died`] for the daemon to
    /// log; a loop that cannot publish is not left running blind.
    pub fn run(mut self, stop: Arc<AtomicBool>) -> Ended {
        let mut pacer = Pacer::new(self.timing.period);
        loop {
            let t = pacer.wait();
            let now_us = self.epoch.elapsed().as_micros() as u64;
            let stopping = stop.load(Ordering::Relaxed);
            match catch_unwind(AssertUnwindSafe(|| self.step(t, now_us, stopping))) {
                Ok(true) => return Ended::Stopped,
                Ok(false) => {}
                Err(_) => {
                    // Plain atomics first: the partner powers down even if
                    // the side panics again below.
                    self.ports.signals.request_shutdown();
                    self.wake();
                    self.panicked = true;
                    self.hold_until_us = None;
                    // Each guarded on its own, the safe command first; a
                    // second panic leaves nothing more this thread could
                    // do, and the driver's watchdog drops the enable line
                    // (HARDWARE.md §3).
                    let _ = catch_unwind(AssertUnwindSafe(|| self.side.emergency_stop()));
                    let _ = catch_unwind(AssertUnwindSafe(|| self.side.set_amplifiers(false)));
                    // A last snapshot: powered down, not holding, the cause
                    // latched (unless an earlier one is). Not `finished`:
                    // `/status` then says the thread is not answering.
                    let _ = catch_unwind(AssertUnwindSafe(|| {
                        let _ = self.safety.command(Command::SwitchOff);
                        self.safety.raise(Fault::ControlPanic, now_us);
                        self.last_fault = Some((Fault::ControlPanic, now_us));
                        self.publish(now_us, false);
                    }));
                    return Ended::Died;
                }
            }
        }
    }

    /// One tick at control-clock time `now_us` (µs) with the timing `t`;
    /// `stopping` powers down, tells the partner and finishes. Returns whether
    /// the node has finished.
    pub fn step(&mut self, t: TickTime, now_us: u64, stopping: bool) -> bool {
        self.now_us = now_us;
        self.last_tick = t;
        self.stats.lateness.record(t.late.as_secs_f64() * 1e6);
        if self.ticks > 0 {
            self.stats.period.record(t.elapsed.as_secs_f64() * 1e6);
        }
        self.stats.skipped += t.skipped;
        if t.late > self.timing.miss_threshold {
            self.stats.misses += 1;
            self.miss_streak += 1;
        } else {
            self.miss_streak = 0;
        }
        if t.late > self.timing.max_stall {
            let ms = t.late.as_millis().min(u128::from(u32::MAX)) as u32;
            self.log(LogEvent::Stall { ms });
            if self.safety.amplifiers() || self.hold_until_us.is_some() {
                self.fail(Fault::Stalled { ms }, now_us);
            }
        }
        // A streak during a controlled stop ends the hold too.
        if self.miss_streak >= self.timing.max_miss_streak
            && (self.safety.fault().is_none() || self.hold_until_us.is_some())
        {
            self.log(LogEvent::Overrun {
                streak: self.miss_streak,
            });
            self.fail(Fault::DeadlineOverrun, now_us);
        }
        let period = self.timing.period.as_secs_f64();
        let elapsed = t.elapsed.as_secs_f64();
        let dt = controller_step(elapsed, period);
        if self.panicked {
            self.side.emergency_stop();
            self.drain_inputs(now_us);
        } else if catch_unwind(AssertUnwindSafe(|| self.tick(now_us, dt, elapsed))).is_err() {
            self.panicked = true;
            self.hold_until_us = None;
            self.side.emergency_stop();
            self.log(LogEvent::Panic);
            self.fail(Fault::ControlPanic, now_us);
        }
        if stopping {
            let _ = self.safety.command(Command::SwitchOff);
            self.side.set_amplifiers(false);
            self.side.emergency_stop();
            self.ports.signals.request_shutdown();
            self.wake();
            self.log_changes();
            self.publish(now_us, true);
            return true;
        }
        self.publish(now_us, false);
        false
    }

    fn log(&mut self, e: LogEvent) {
        if self.ports.log.push(e).is_err() {
            self.dropped_logs += 1;
        }
        self.record(Record::Event(self.now_us, e));
    }

    /// Hand a record to the writer thread; a full ring drops it and counts.
    fn record(&mut self, r: Record) {
        if let Some(p) = self.ports.record.as_mut() {
            if p.push(r).is_err() {
                self.dropped_records += 1;
            }
        }
    }

    fn wake(&self) {
        if let Some(w) = &self.ports.wake {
            w.wake();
        }
    }

    fn fail(&mut self, fault: Fault, now_us: u64) {
        let was_teleoperating = self.teleoperating;
        self.safety.raise(fault, now_us);
        self.begin_stop(fault, was_teleoperating, now_us);
        self.side.set_amplifiers(self.hold_until_us.is_some());
        self.ports.signals.request_close(CloseCode::ControlFailure);
        self.wake();
        self.log_changes();
    }

    /// A category-1 fault during teleoperation holds the pose under control
    /// for the side's controlled-stop time; anything else stops at once.
    /// `was_teleoperating` is the node's view at the start of this tick (the
    /// safety machine may already have ended teleoperation for the same
    /// event, as a partner's state saying it powered down does). A hold
    /// never follows a category-0 stop of the same teleoperation: a link
    /// loss after a station fault or a stall (our own close coming back the
    /// next tick, or the partner's queued behind a freeze) would otherwise
    /// power the arm again.
    fn begin_stop(&mut self, fault: Fault, was_teleoperating: bool, now_us: u64) {
        let hold = self.side.controlled_stop();
        self.last_fault = Some((fault, now_us));
        self.hold_until_us = match fault.category() {
            StopCategory::One
                if was_teleoperating
                    && !self.stopped_at_once
                    && !hold.is_zero()
                    && !self.panicked =>
            {
                Some(now_us + hold.as_micros() as u64)
            }
            StopCategory::One => self.hold_until_us,
            StopCategory::Zero => {
                self.stopped_at_once = true;
                None
            }
        };
    }

    fn link_down(&mut self, fault: Fault, now_us: u64) {
        let was_teleoperating = self.teleoperating;
        self.remote = None;
        self.safety.link_down(fault, now_us);
        self.begin_stop(fault, was_teleoperating, now_us);
    }

    fn raise(&mut self, fault: Fault, now_us: u64) {
        let was_teleoperating = self.teleoperating;
        self.safety.raise(fault, now_us);
        self.begin_stop(fault, was_teleoperating, now_us);
    }

    /// Take the hardware's readings; a new condition powers down at once
    /// (category 0) and latches its cause, without closing the link.
    fn poll_hardware(&mut self, now_us: u64) {
        match self.side.poll_hardware() {
            Ok(()) => self.hardware = None,
            Err(h) => {
                // The same condition lasting is one fault, not one per tick.
                let same = matches!(
                    (self.hardware, h),
                    (
                        Some(HardwareFault::DriverStalled { .. }),
                        HardwareFault::DriverStalled { .. }
                    )
                ) || self.hardware == Some(h);
                self.hardware = Some(h);
                if !same {
                    self.log(LogEvent::Hardware(h));
                    self.hold_until_us = None;
                    self.raise(Fault::Hardware(h), now_us);
                    self.hold_until_us = None;
                    self.side.set_amplifiers(false);
                    self.log_changes();
                }
            }
        }
    }

    fn tick(&mut self, now_us: u64, dt: f64, elapsed: f64) {
        self.poll_hardware(now_us);
        self.drain_inputs(now_us);
        self.tick_gains(now_us);
        let teleop = self.safety.teleoperating();
        if teleop != self.teleoperating {
            self.side.set_teleoperation(teleop);
            self.teleoperating = teleop;
            if teleop {
                self.stopped_at_once = false;
            }
        }
        if teleop || self.safety.amplifiers() {
            self.hold_until_us = None;
        }
        if self.hold_until_us.is_some_and(|u| now_us >= u) {
            self.hold_until_us = None;
            self.log(LogEvent::ControlledStopDone);
        }
        let holding = self.hold_until_us.is_some();
        self.side
            .set_amplifiers(self.safety.amplifiers() || holding);
        let flags = (self.safety.amplifiers(), self.safety.reported_read());
        let mode = match (teleop, holding, self.safety.aligning()) {
            (true, ..) => Mode::Teleoperate,
            (false, true, _) => Mode::Hold,
            (false, false, true) => Mode::Align,
            (false, false, false) => Mode::Off,
        };
        let input = TickInput {
            mode,
            flags,
            now_us,
            dt,
            elapsed,
        };
        match self.side.tick(self.remote.as_ref(), input) {
            Ok(local) => {
                if mode == Mode::Align && self.side.aligned() {
                    self.safety.aligned();
                }
                // A full ring means the network is not draining: the state is
                // stale anyway, and the partner's watchdog handles it.
                if self.ports.outbound.push(Outbound::State(local)).is_ok() {
                    self.wake();
                }
            }
            Err(f) => {
                self.station_fault = Some(f);
                self.log(LogEvent::Station(f));
                self.hold_until_us = None;
                self.fail(Fault::ControlFault, now_us);
                self.side.set_amplifiers(false);
            }
        }
        self.log_changes();
    }

    fn log_changes(&mut self) {
        while let Some(c) = self.safety.next_change() {
            self.log(LogEvent::Safety(c));
        }
    }
}
