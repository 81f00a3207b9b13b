//! The control thread of a daemon: absolute deadlines, the safety state
//! machine, the station tick, and the wait-free exchange with the network and
//! the operator endpoint.
//!
//! Per tick: drain what the network and the operator sent → apply it to the
//! safety machine → power the amplifiers as it says → run the station (or
//! hold the safe state) → hand this tick's state to the network → publish a
//! status snapshot. A panic in the tick is caught: the amplifiers are powered
//! down, the cause latched, and the loop continues in the safe state only.

use crate::bridge::{
    CommandRequest, Inbound, Joints, LogEvent, OperatorCommand, Outbound, Status, Truth,
};
use crate::stats::LoopStats;
use rtrb::{Consumer, Producer};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_protocol::safety::{Command, Fault, Refused, Safety, Side as SafetySide};
use teleop_protocol::CloseCode;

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
    /// Power the amplifiers.
    fn set_amplifiers(&mut self, on: bool);
    /// Teleoperation starts (`true`: restart the observers) or stops.
    fn set_teleoperation(&mut self, on: bool);
    /// Extra conditions for Read on this side.
    ///
    /// # Errors
    /// The reason it is refused.
    fn check_read(&self, remote: Option<&Self::Remote>) -> Result<(), Refused>;
    /// One control period: run the station if `teleoperating`, hold the safe
    /// state otherwise; `flags` = this side's (amplifiers, read) to report.
    ///
    /// # Errors
    /// The station's fault; the station has already written its safe command.
    fn tick(
        &mut self,
        remote: Option<&Self::Remote>,
        teleoperating: bool,
        flags: (bool, bool),
        now_us: u64,
        dt: f64,
    ) -> Result<Self::Local, teleop_control::station::Fault>;
    /// Write the safe command whatever state the controller is in (after a panic).
    fn emergency_stop(&mut self);
    /// Latest joint values for `/status`.
    fn joints(&self) -> Joints;
    /// Simulator ground truth, if the backend has one.
    fn truth(&self) -> Option<Truth>;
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
}

/// The control thread's ends of the exchange structures.
pub struct Ports<S: Side> {
    /// From the network.
    pub inbound: Consumer<Inbound<S::Remote>>,
    /// From the operator endpoint.
    pub commands: Consumer<CommandRequest>,
    /// To the network.
    pub outbound: Producer<Outbound<S::Local>>,
    /// To the logger.
    pub log: Producer<LogEvent>,
    /// Status snapshot.
    pub status: triple_buffer::Input<Status>,
    /// Ground truth for reports (simulated backends).
    pub truth: Option<triple_buffer::Input<Truth>>,
}

/// The control thread.
pub struct Node<S: Side> {
    side: S,
    safety: Safety,
    ports: Ports<S>,
    remote: Option<S::Remote>,
    teleoperating: bool,
    station_fault: Option<teleop_control::station::Fault>,
    ack: (u64, Option<Refused>),
    panicked: bool,
    stats: LoopStats,
    summary: crate::stats::LoopSummary,
    ticks: u64,
    epoch: Instant,
}

impl<S: Side> Node<S> {
    /// A node; amplifiers are commanded off at once.
    pub fn new(mut side: S, ports: Ports<S>, epoch: Instant) -> Self {
        side.set_amplifiers(false);
        Self {
            side,
            safety: Safety::new(S::SIDE),
            ports,
            remote: None,
            teleoperating: false,
            station_fault: None,
            ack: (0, None),
            panicked: false,
            stats: LoopStats::default(),
            summary: crate::stats::LoopSummary::default(),
            ticks: 0,
            epoch,
        }
    }

    fn now_us(&self) -> u64 {
        self.epoch.elapsed().as_micros() as u64
    }

    /// Run until `stop` is set, then power down, tell the partner, and return.
    pub fn run(mut self, timing: Timing, stop: Arc<AtomicBool>) {
        let period = timing.period;
        let dt = period.as_secs_f64();
        let mut deadline = Instant::now() + period;
        let mut last_start: Option<Instant> = None;
        let mut streak = 0u32;
        loop {
            let now = Instant::now();
            if deadline > now {
                std::thread::sleep(deadline - now);
            }
            let start = Instant::now();
            let late = start.saturating_duration_since(deadline);
            self.stats.lateness.record(late.as_secs_f64() * 1e6);
            if let Some(prev) = last_start {
                self.stats.period.record((start - prev).as_secs_f64() * 1e6);
            }
            last_start = Some(start);
            if late > timing.miss_threshold {
                self.stats.misses += 1;
                streak += 1;
            } else {
                streak = 0;
            }
            // After a stall, resynchronise instead of bursting through missed ticks.
            if late > period {
                self.stats.skipped += (late.as_nanos() / period.as_nanos()) as u64;
                deadline = start;
            }
            deadline += period;
            let now_us = self.now_us();
            if streak >= timing.max_miss_streak && self.safety.fault().is_none() {
                let _ = self.ports.log.push(LogEvent::Overrun { streak });
                self.fail(Fault::DeadlineOverrun, now_us);
            }
            let stopping = stop.load(Ordering::Relaxed);
            if self.panicked {
                self.side.emergency_stop();
                self.drain_inputs(now_us);
            } else if catch_unwind(AssertUnwindSafe(|| self.tick(now_us, dt))).is_err() {
                self.panicked = true;
                self.side.emergency_stop();
                let _ = self.ports.log.push(LogEvent::Panic);
                self.fail(Fault::ControlPanic, now_us);
            }
            if stopping {
                let _ = self.safety.command(Command::SwitchOff);
                self.side.set_amplifiers(false);
                self.side.emergency_stop();
                let _ = self.ports.outbound.push(Outbound::Shutdown);
                self.log_changes();
                self.publish(now_us, true);
                return;
            }
            self.publish(now_us, false);
        }
    }

    fn fail(&mut self, fault: Fault, now_us: u64) {
        self.safety.raise(fault, now_us);
        self.side.set_amplifiers(false);
        let _ = self
            .ports
            .outbound
            .push(Outbound::Close(CloseCode::ControlFailure));
        self.log_changes();
    }

    fn drain_inputs(&mut self, now_us: u64) {
        while let Ok(m) = self.ports.inbound.pop() {
            match m {
                Inbound::LinkUp => self.safety.link_up(),
                Inbound::LinkDown(f) => {
                    self.remote = None;
                    self.safety.link_down(f, now_us);
                }
                Inbound::Remote(r) => {
                    let (a, read) = S::partner_flags(&r);
                    self.remote = Some(r);
                    self.safety.partner(a, read);
                }
                Inbound::PartnerSwitchOff => self.safety.raise(Fault::PartnerSwitchOff, now_us),
                Inbound::PartnerShutdown => self.safety.raise(Fault::PartnerShutdown, now_us),
            }
        }
        while let Ok(req) = self.ports.commands.pop() {
            let result = match req.command {
                OperatorCommand::SwitchOn => self.safety.command(Command::SwitchOn),
                OperatorCommand::SwitchOff => {
                    let _ = self.ports.outbound.push(Outbound::SwitchOff);
                    self.safety.command(Command::SwitchOff)
                }
                OperatorCommand::Read if self.panicked => Err(Refused::AmplifiersOff),
                OperatorCommand::Read => self
                    .side
                    .check_read(self.remote.as_ref())
                    .and_then(|()| self.safety.command(Command::Read)),
            };
            let _ = self.ports.log.push(match result {
                Ok(()) => LogEvent::Accepted(req.command),
                Err(r) => LogEvent::Refused(req.command, r),
            });
            self.ack = (req.seq, result.err());
        }
        if self.panicked {
            // A panicked controller is never trusted again in this process.
            let _ = self.safety.command(Command::SwitchOff);
        }
        self.log_changes();
    }

    fn tick(&mut self, now_us: u64, dt: f64) {
        self.drain_inputs(now_us);
        let teleop = self.safety.teleoperating();
        if teleop != self.teleoperating {
            self.side.set_teleoperation(teleop);
            self.teleoperating = teleop;
        }
        self.side.set_amplifiers(self.safety.amplifiers());
        let flags = (self.safety.amplifiers(), self.safety.read());
        match self
            .side
            .tick(self.remote.as_ref(), teleop, flags, now_us, dt)
        {
            Ok(local) => {
                // A full ring means the network is not draining: the state is stale anyway.
                let _ = self.ports.outbound.push(Outbound::State(local));
            }
            Err(f) => {
                self.station_fault = Some(f);
                let _ = self.ports.log.push(LogEvent::Station(f));
                self.fail(Fault::ControlFault, now_us);
            }
        }
        self.log_changes();
    }

    fn log_changes(&mut self) {
        for c in self.safety.drain_changes() {
            let _ = self.ports.log.push(LogEvent::Safety(c));
        }
    }

    fn publish(&mut self, now_us: u64, finished: bool) {
        // Percentiles scan the histogram: refresh them every 100 ticks; counters stay live.
        if self.ticks.is_multiple_of(100) || finished {
            self.summary = self.stats.summary();
        }
        self.summary.misses = self.stats.misses;
        self.summary.skipped = self.stats.skipped;
        self.ticks += 1;
        let status = Status {
            time_us: now_us,
            link: self.safety.link(),
            amplifiers: self.safety.amplifiers(),
            read: self.safety.read(),
            teleoperating: self.safety.teleoperating(),
            fault: self.safety.fault(),
            station_fault: self.station_fault,
            loop_stats: self.summary,
            joints: self.side.joints(),
            ack: self.ack,
            finished,
        };
        self.ports.status.write(status);
        if let (Some(t), Some(truth)) = (self.ports.truth.as_mut(), self.side.truth()) {
            t.write(truth);
        }
    }
}
