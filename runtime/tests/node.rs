//! The control thread's fault handling with a scripted side: a panic in the
//! tick, a deadline-overrun streak, and the operator procedure.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_protocol::safety::{Fault, Refused, Side as SafetySide};
use teleop_runtime::bridge::{
    CommandRequest, Inbound, Joints, OperatorCommand, Outbound, Status, Truth,
};
use teleop_runtime::node::{Node, Ports, Side, Timing};

/// A side that records amplifier power and misbehaves on request.
struct Scripted {
    amplifiers: Arc<AtomicBool>,
    panic_after: Option<u32>,
    sleep: Duration,
    ticks: u32,
}

impl Side for Scripted {
    type Local = u32;
    type Remote = (bool, bool);
    const SIDE: SafetySide = SafetySide::Leader;
    fn partner_flags(r: &(bool, bool)) -> (bool, bool) {
        *r
    }
    fn set_amplifiers(&mut self, on: bool) {
        self.amplifiers.store(on, Ordering::SeqCst);
    }
    fn set_teleoperation(&mut self, _: bool) {}
    fn check_read(&self, _: Option<&(bool, bool)>) -> Result<(), Refused> {
        Ok(())
    }
    fn tick(
        &mut self,
        _: Option<&(bool, bool)>,
        teleop: bool,
        _: (bool, bool),
        _: u64,
        _: f64,
    ) -> Result<u32, teleop_control::station::Fault> {
        if teleop {
            self.ticks += 1;
            if self.panic_after.is_some_and(|n| self.ticks > n) {
                panic!("injected fault in the control tick");
            }
            std::thread::sleep(self.sleep);
        }
        Ok(self.ticks)
    }
    fn emergency_stop(&mut self) {
        self.amplifiers.store(false, Ordering::SeqCst);
    }
    fn joints(&self) -> Joints {
        Joints::default()
    }
    fn truth(&self) -> Option<Truth> {
        None
    }
}

struct Harness {
    inbound: rtrb::Producer<Inbound<(bool, bool)>>,
    commands: rtrb::Producer<CommandRequest>,
    outbound: rtrb::Consumer<Outbound<u32>>,
    status: triple_buffer::Output<Status>,
    stop: Arc<AtomicBool>,
    amplifiers: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

fn start(panic_after: Option<u32>, sleep: Duration) -> Harness {
    let (in_tx, in_rx) = rtrb::RingBuffer::new(64);
    let (cmd_tx, cmd_rx) = rtrb::RingBuffer::new(64);
    let (out_tx, out_rx) = rtrb::RingBuffer::new(100_000);
    let (log_tx, _log_rx) = rtrb::RingBuffer::new(100_000);
    let (status_in, status_out) = triple_buffer::triple_buffer(&Status::default());
    let amplifiers = Arc::new(AtomicBool::new(true)); // "in case they were up"
    let side = Scripted {
        amplifiers: amplifiers.clone(),
        panic_after,
        sleep,
        ticks: 0,
    };
    let ports = Ports {
        inbound: in_rx,
        commands: cmd_rx,
        outbound: out_tx,
        log: log_tx,
        status: status_in,
        truth: None,
    };
    let node = Node::new(side, ports, Instant::now());
    assert!(
        !amplifiers.load(Ordering::SeqCst),
        "amplifiers commanded down at start"
    );
    let stop = Arc::new(AtomicBool::new(false));
    let timing = Timing {
        period: Duration::from_millis(1),
        miss_threshold: Duration::from_millis(1),
        max_miss_streak: 3,
    };
    let s = stop.clone();
    let thread = std::thread::spawn(move || node.run(timing, s));
    Harness {
        inbound: in_tx,
        commands: cmd_tx,
        outbound: out_rx,
        status: status_out,
        stop,
        amplifiers,
        thread: Some(thread),
    }
}

impl Harness {
    fn wait(&mut self, what: &str, pred: impl Fn(&Status) -> bool) -> Status {
        let t = Instant::now();
        loop {
            let s = *self.status.read();
            if pred(&s) {
                return s;
            }
            assert!(
                t.elapsed() < Duration::from_secs(10),
                "timed out waiting for {what}: {s:?}"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    fn command(&mut self, seq: u64, command: OperatorCommand) -> Option<Refused> {
        self.commands.push(CommandRequest { seq, command }).unwrap();
        self.wait("ack", |s| s.ack.0 == seq).ack.1
    }

    fn teleoperate(&mut self) {
        assert_eq!(
            self.command(1, OperatorCommand::SwitchOn),
            Some(Refused::LinkDown)
        );
        self.inbound.push(Inbound::LinkUp).unwrap();
        self.inbound.push(Inbound::Remote((true, true))).unwrap();
        assert_eq!(
            self.command(2, OperatorCommand::Read),
            Some(Refused::AmplifiersOff)
        );
        assert_eq!(self.command(3, OperatorCommand::SwitchOn), None);
        assert_eq!(self.command(4, OperatorCommand::Read), None);
        self.wait("teleoperation", |s| s.teleoperating);
        assert!(self.amplifiers.load(Ordering::SeqCst));
    }

    fn closes_with_control_failure(&mut self) -> bool {
        std::iter::from_fn(|| self.outbound.pop().ok()).any(|o| {
            matches!(
                o,
                Outbound::Close(teleop_protocol::CloseCode::ControlFailure)
            )
        })
    }
}

impl Drop for Harness {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[test]
fn a_panic_in_the_tick_powers_down_latches_and_is_never_trusted_again() {
    let mut h = start(Some(5), Duration::ZERO);
    h.teleoperate();
    let s = h.wait("the panic fault", |s| s.fault.is_some());
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::ControlPanic));
    assert!(!s.amplifiers && !s.teleoperating);
    assert!(
        !h.amplifiers.load(Ordering::SeqCst),
        "hardware powered down"
    );
    assert!(h.closes_with_control_failure(), "the partner is told");
    // the loop is still alive and refuses to move again
    assert_eq!(h.command(10, OperatorCommand::SwitchOn), None);
    assert_eq!(
        h.command(11, OperatorCommand::Read),
        Some(Refused::AmplifiersOff)
    );
    std::thread::sleep(Duration::from_millis(20));
    assert!(!h.amplifiers.load(Ordering::SeqCst));
}

#[test]
fn a_deadline_overrun_streak_powers_down() {
    // Each teleoperation tick takes 20 ms against a 1 ms period and threshold.
    let mut h = start(None, Duration::from_millis(20));
    h.teleoperate();
    let s = h.wait("the overrun fault", |s| s.fault.is_some());
    assert_eq!(s.fault.map(|f| f.0), Some(Fault::DeadlineOverrun));
    assert!(s.loop_stats.misses >= 3, "{:?}", s.loop_stats);
    assert!(!h.amplifiers.load(Ordering::SeqCst));
    assert!(h.closes_with_control_failure());
}

#[test]
fn link_loss_powers_down_and_switching_on_again_needs_the_link() {
    let mut h = start(None, Duration::ZERO);
    h.teleoperate();
    h.inbound
        .push(Inbound::LinkDown(Fault::ConnectionLost))
        .unwrap();
    let s = h.wait("link down", |s| !s.link);
    assert!(!s.amplifiers && s.fault.map(|f| f.0) == Some(Fault::ConnectionLost));
    assert_eq!(
        h.command(20, OperatorCommand::SwitchOn),
        Some(Refused::LinkDown)
    );
    h.inbound.push(Inbound::LinkUp).unwrap();
    h.wait("link up", |s| s.link);
    assert!(
        h.status.read().fault.is_some(),
        "the fault stays latched until the operator acts"
    );
    assert!(!h.amplifiers.load(Ordering::SeqCst));
    assert_eq!(h.command(21, OperatorCommand::SwitchOn), None);
    assert!(h.status.read().fault.is_none());
}
