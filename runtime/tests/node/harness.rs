//! The node tests' harness: a scripted side and a node stepped in
//! simulated time.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_protocol::safety::{Refused, Side as SafetySide};
use teleop_runtime::bridge::{
    CommandRequest, Inbound, Joints, OperatorCommand, Outbound, Signals, Status, Truth,
};
use teleop_runtime::node::{Mode, Node, Ports, Side, TickInput, TickTime, Timing};

pub const PERIOD: Duration = Duration::from_millis(1);

/// A side that records amplifier power and what it was told, and misbehaves on request.
pub struct Scripted {
    pub amplifiers: Arc<AtomicBool>,
    pub panic_after: Option<u32>,
    /// Teleoperation ticks after which the station reports a fault.
    pub fault_after: Option<u32>,
    /// The call of `joints` (made while publishing, outside the tick's
    /// guard) that panics, once.
    pub joints_panic_at: Option<u32>,
    pub joints_calls: std::sync::atomic::AtomicU32,
    pub hold: Duration,
    pub ticks: u32,
    pub last: Arc<std::sync::Mutex<Option<TickInput>>>,
}

impl Side for Scripted {
    type Local = u32;
    /// `(amplifiers, read, sent_us)`.
    type Remote = (bool, bool, u64);
    const SIDE: SafetySide = SafetySide::Follower;
    fn partner_flags(r: &(bool, bool, u64)) -> (bool, bool) {
        (r.0, r.1)
    }
    fn sent_us(r: &(bool, bool, u64)) -> Option<u64> {
        Some(r.2)
    }
    fn set_amplifiers(&mut self, on: bool) {
        self.amplifiers.store(on, Ordering::SeqCst);
    }
    fn set_teleoperation(&mut self, _: bool) {}
    fn controlled_stop(&self) -> Duration {
        self.hold
    }
    fn check_read(&self, _: Option<&(bool, bool, u64)>) -> Result<(), Refused> {
        Ok(())
    }
    fn tick(
        &mut self,
        _: Option<&(bool, bool, u64)>,
        t: TickInput,
    ) -> Result<u32, teleop_control::station::Fault> {
        *self.last.lock().unwrap() = Some(t);
        if t.mode == Mode::Teleoperate {
            self.ticks += 1;
            if self.panic_after.is_some_and(|n| self.ticks > n) {
                panic!("injected fault in the control tick");
            }
            if self.fault_after.is_some_and(|n| self.ticks > n) {
                return Err(teleop_control::station::Fault::NonFiniteCommand { joint: 1 });
            }
        }
        Ok(self.ticks)
    }
    fn emergency_stop(&mut self) {
        self.amplifiers.store(false, Ordering::SeqCst);
    }
    fn joints(&self) -> Joints {
        let n = self.joints_calls.fetch_add(1, Ordering::SeqCst) + 1;
        if self.joints_panic_at == Some(n) {
            panic!("injected fault while publishing");
        }
        Joints::default()
    }
    fn truth(&self) -> Option<Truth> {
        None
    }
}

pub struct Harness {
    pub node: Node<Scripted>,
    pub inbound: rtrb::Producer<Inbound<(bool, bool, u64)>>,
    pub commands: rtrb::Producer<CommandRequest>,
    pub _outbound: rtrb::Consumer<Outbound<u32>>,
    pub status: triple_buffer::Output<Status>,
    pub signals: Arc<Signals>,
    pub amplifiers: Arc<AtomicBool>,
    pub last: Arc<std::sync::Mutex<Option<TickInput>>>,
    pub now_us: u64,
    pub seq: u64,
}

pub fn start(panic_after: Option<u32>, hold: Duration, inbound_slots: usize) -> Harness {
    start_with(panic_after, None, hold, inbound_slots, None)
}

pub fn start_with(
    panic_after: Option<u32>,
    fault_after: Option<u32>,
    hold: Duration,
    inbound_slots: usize,
    record: Option<rtrb::Producer<teleop_runtime::record::Record>>,
) -> Harness {
    start_full(panic_after, fault_after, None, hold, inbound_slots, record)
}

pub fn start_full(
    panic_after: Option<u32>,
    fault_after: Option<u32>,
    joints_panic_at: Option<u32>,
    hold: Duration,
    inbound_slots: usize,
    record: Option<rtrb::Producer<teleop_runtime::record::Record>>,
) -> Harness {
    let (in_tx, in_rx) = rtrb::RingBuffer::new(inbound_slots);
    let (cmd_tx, cmd_rx) = rtrb::RingBuffer::new(64);
    let (out_tx, out_rx) = rtrb::RingBuffer::new(100_000);
    let (log_tx, _log_rx) = rtrb::RingBuffer::new(100_000);
    let (status_in, status_out) = triple_buffer::triple_buffer(&Status::default());
    let amplifiers = Arc::new(AtomicBool::new(true)); // "in case they were up"
    let last = Arc::new(std::sync::Mutex::new(None));
    let side = Scripted {
        amplifiers: amplifiers.clone(),
        panic_after,
        fault_after,
        joints_panic_at,
        joints_calls: Default::default(),
        hold,
        ticks: 0,
        last: last.clone(),
    };
    let signals = Arc::new(Signals::default());
    let ports = Ports {
        inbound: in_rx,
        commands: cmd_rx,
        outbound: out_tx,
        signals: signals.clone(),
        wake: None,
        log: log_tx,
        status: status_in,
        truth: None,
        record,
    };
    let timing = Timing {
        period: PERIOD,
        miss_threshold: Duration::from_millis(1),
        max_miss_streak: 3,
        max_stall: Duration::from_millis(20),
        remote_timeout: Duration::from_millis(50),
    };
    let node = Node::new(side, ports, timing, Instant::now());
    assert!(
        !amplifiers.load(Ordering::SeqCst),
        "amplifiers commanded down at start"
    );
    Harness {
        node,
        inbound: in_tx,
        commands: cmd_tx,
        _outbound: out_rx,
        status: status_out,
        signals,
        amplifiers,
        last,
        now_us: 0,
        seq: 0,
    }
}

impl Harness {
    /// One tick that starts `late` after its deadline.
    pub fn step_late(&mut self, late: Duration) -> Status {
        let elapsed = PERIOD + late;
        self.now_us += elapsed.as_micros() as u64;
        let t = TickTime {
            late,
            elapsed,
            skipped: 0,
        };
        self.node.step(t, self.now_us, false);
        *self.status.read()
    }

    pub fn step(&mut self) -> Status {
        self.step_late(Duration::ZERO)
    }

    /// Step until `pred` holds; the number of ticks it took.
    pub fn until(&mut self, what: &str, limit: u32, pred: impl Fn(&Status) -> bool) -> u32 {
        for n in 1..=limit {
            if pred(&self.step()) {
                return n;
            }
        }
        panic!("{what} not within {limit} ticks: {:?}", self.status.read());
    }

    /// Queue an operator command for the next tick, given at `issued_us`
    /// (µs, `None`: no time of issue); its sequence number is `self.seq`.
    pub fn queue(&mut self, command: OperatorCommand, issued_us: Option<u64>) {
        self.seq += 1;
        self.commands
            .push(CommandRequest {
                seq: self.seq,
                command,
                issued_us,
            })
            .unwrap();
    }

    pub fn command(&mut self, command: OperatorCommand) -> Option<Refused> {
        self.queue(command, None);
        self.step().ack.1
    }

    /// Link up, partner on and reading, both commands: teleoperation runs.
    pub fn teleoperate(&mut self) {
        assert_eq!(
            self.command(OperatorCommand::SwitchOn),
            Some(Refused::LinkDown)
        );
        self.inbound.push(Inbound::LinkUp).unwrap();
        self.inbound
            .push(Inbound::Remote((true, true, self.now_us)))
            .unwrap();
        assert_eq!(
            self.command(OperatorCommand::Read),
            Some(Refused::AmplifiersOff)
        );
        assert_eq!(self.command(OperatorCommand::SwitchOn), None);
        self.feed();
        assert_eq!(self.command(OperatorCommand::Read), None);
        self.feed();
        assert!(self.step().teleoperating);
        assert!(self.amplifiers.load(Ordering::SeqCst));
    }

    /// The partner's state of this tick.
    pub fn feed(&mut self) {
        self.inbound
            .push(Inbound::Remote((true, true, self.now_us)))
            .unwrap();
    }

    pub fn off(&self) -> bool {
        !self.amplifiers.load(Ordering::SeqCst)
    }
}
