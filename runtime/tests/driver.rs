//! The `external` backend's watchdogs and latches in simulated time: a
//! daemon's control thread ([`Node`]) on a real [`External`] socket, and a
//! driver this test plays frame by frame. A driver that stops answering
//! powers the daemon down in exactly 2 periods with "driver stalled"; the
//! e-stop input latches a category-0 stop that no network message and no
//! switch-on clears while it is pressed; a wrapped encoder is refused; an
//! amplifier the driver reports not ready and a malformed sensor frame power
//! down at once; the enable line is a line of its own.

use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use teleop_protocol::safety::{Fault, HardwareFault, Refused, Side as SafetySide};
use teleop_runtime::bridge::{CommandRequest, Inbound, Joints, OperatorCommand, Status, Truth};
use teleop_runtime::hardware::calibration::{Calibration, DEFAULT_COUNTS_PER_REV};
use teleop_runtime::hardware::frame::{sensor_flags, CommandFrame, SensorFrame};
use teleop_runtime::hardware::External;
use teleop_runtime::node::{Node, Ports, Side, TickInput, TickTime, Timing};

const PERIOD: Duration = Duration::from_millis(1);

struct Ext(External);

impl Side for Ext {
    type Local = u32;
    type Remote = (bool, bool);
    const SIDE: SafetySide = SafetySide::Leader;
    fn partner_flags(r: &(bool, bool)) -> (bool, bool) {
        *r
    }
    fn set_amplifiers(&mut self, on: bool) {
        self.0.set_enable(on);
    }
    fn set_teleoperation(&mut self, on: bool) {
        self.0.set_teleoperating(on);
    }
    fn check_read(&self, _: Option<&(bool, bool)>) -> Result<(), Refused> {
        Ok(())
    }
    fn poll_hardware(&mut self) -> Result<(), HardwareFault> {
        self.0.poll()
    }
    fn tick(
        &mut self,
        _: Option<&(bool, bool)>,
        _: TickInput,
    ) -> Result<u32, teleop_control::station::Fault> {
        self.0.write_si([1.0, -2.0, 3.0]);
        Ok(0)
    }
    fn emergency_stop(&mut self) {
        self.0.set_enable(false);
    }
    fn joints(&self) -> Joints {
        Joints::default()
    }
    fn truth(&self) -> Option<Truth> {
        None
    }
}

/// The driver this test plays.
struct Driver {
    socket: UnixDatagram,
    seq: u64,
    flags: u16,
    counts: [i64; 3],
    /// Command frames received so far.
    commands: Vec<CommandFrame>,
}

impl Driver {
    /// Answer every command frame waiting with one sensor frame.
    fn answer(&mut self) {
        let mut buf = [0u8; 64];
        while let Ok((n, from)) = self.socket.recv_from(&mut buf) {
            let c = CommandFrame::decode(&buf[..n]).unwrap();
            self.commands.push(c);
            self.seq += 1;
            let f = SensorFrame {
                flags: self.flags,
                driver_seq: self.seq,
                echo_seq: c.daemon_seq,
                counts: self.counts,
                ..SensorFrame::default()
            };
            let mut out = [0u8; 144];
            let k = f.encode(&mut out);
            self.socket.send_to_addr(&out[..k], &from).unwrap();
        }
    }

    /// Answer every command frame waiting with a frame of the wrong size.
    fn answer_malformed(&mut self) {
        let mut buf = [0u8; 64];
        while let Ok((n, from)) = self.socket.recv_from(&mut buf) {
            self.commands.push(CommandFrame::decode(&buf[..n]).unwrap());
            self.socket.send_to_addr(&[0x5a; 17], &from).unwrap();
        }
    }

    /// Drop what is waiting, unanswered.
    fn ignore(&mut self) {
        let mut buf = [0u8; 64];
        while let Ok((n, _)) = self.socket.recv_from(&mut buf) {
            self.commands.push(CommandFrame::decode(&buf[..n]).unwrap());
        }
    }
}

struct Harness {
    node: Node<Ext>,
    inbound: rtrb::Producer<Inbound<(bool, bool)>>,
    commands: rtrb::Producer<CommandRequest>,
    _out: rtrb::Consumer<teleop_runtime::bridge::Outbound<u32>>,
    _log: rtrb::Consumer<teleop_runtime::bridge::LogEvent>,
    status: triple_buffer::Output<Status>,
    driver: Driver,
    now_us: u64,
    seq: u64,
    _dir: Dir,
}

struct Dir(PathBuf);
impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn start(tag: &str, counts: [i64; 3]) -> Harness {
    let dir = std::env::temp_dir().join(format!("teleop-driver-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("driver.sock");
    let socket = UnixDatagram::bind(&path).unwrap();
    socket.set_nonblocking(true).unwrap();
    let cal = Calibration::identity([-200.0; 3], [200.0; 3], [10.0; 3]);
    let ext = External::open(&path, &dir.join("daemon.sock"), cal, 2).unwrap();
    let (in_tx, in_rx) = rtrb::RingBuffer::new(64);
    let (cmd_tx, cmd_rx) = rtrb::RingBuffer::new(64);
    let (out_tx, out_rx) = rtrb::RingBuffer::new(100_000);
    let (log_tx, log_rx) = rtrb::RingBuffer::new(100_000);
    let (status_in, status_out) = triple_buffer::triple_buffer(&Status::default());
    let ports = Ports {
        inbound: in_rx,
        commands: cmd_rx,
        outbound: out_tx,
        signals: Default::default(),
        wake: None,
        log: log_tx,
        status: status_in,
        truth: None,
        record: None,
    };
    let timing = Timing {
        period: PERIOD,
        miss_threshold: Duration::from_millis(1),
        max_miss_streak: 1000,
        max_stall: Duration::from_millis(500),
        remote_timeout: Duration::from_secs(1000),
    };
    Harness {
        node: Node::new(Ext(ext), ports, timing, Instant::now()),
        inbound: in_tx,
        commands: cmd_tx,
        _out: out_rx,
        _log: log_rx,
        status: status_out,
        driver: Driver {
            socket,
            seq: 0,
            flags: sensor_flags::AMP_READY,
            counts,
            commands: Vec::new(),
        },
        now_us: 0,
        seq: 0,
        _dir: Dir(dir),
    }
}

impl Harness {
    /// One tick in simulated time; the driver answers if `answer`.
    fn step(&mut self, answer: bool) -> Status {
        self.now_us += 1000;
        let t = TickTime {
            late: Duration::ZERO,
            elapsed: PERIOD,
            skipped: 0,
        };
        self.node.step(t, self.now_us, false);
        if answer {
            self.driver.answer();
        } else {
            self.driver.ignore();
        }
        *self.status.read()
    }

    fn command(&mut self, c: OperatorCommand) -> Option<Refused> {
        self.seq += 1;
        self.commands
            .push(CommandRequest {
                seq: self.seq,
                command: c,
                issued_us: None,
            })
            .unwrap();
        self.step(true).ack.1
    }

    /// Driver answering, link up, partner on: switched on.
    fn switch_on(&mut self) {
        for _ in 0..5 {
            self.step(true);
        }
        self.inbound.push(Inbound::LinkUp).unwrap();
        self.inbound.push(Inbound::Remote((true, false))).unwrap();
        assert_eq!(self.command(OperatorCommand::SwitchOn), None);
        assert!(self.step(true).amplifiers);
    }
}

/// A driver that restarts under a running machine (its sequence number
/// begins again) is a fault: its hardware state is not what the daemon
/// last saw. The operator may switch on again.
#[test]
fn a_driver_that_restarts_while_on_powers_the_daemon_down() {
    let mut h = start("restart", [0; 3]);
    h.switch_on();
    for _ in 0..20 {
        assert!(h.step(true).amplifiers);
    }
    h.driver.seq = 0;
    h.step(true);
    let s = h.step(true);
    assert!(!s.amplifiers, "still on after the driver restarted");
    let (f, _) = s.fault.unwrap();
    assert!(f.to_string().contains("driver restarted"), "{f}");
    let c = h.driver.commands.last().unwrap();
    assert!(!c.enable(), "enable off: {c:?}");
    for _ in 0..5 {
        h.step(true);
    }
    assert_eq!(h.command(OperatorCommand::SwitchOn), None);
    assert!(h.step(true).amplifiers);
}

#[test]
fn a_driver_that_stops_answering_powers_down_in_two_periods() {
    let mut h = start("stall", [0; 3]);
    h.switch_on();
    let last = h.driver.commands.last().copied().unwrap();
    assert!(last.enable(), "the enable line is on with the amplifiers");
    assert_eq!(last.command, [1.0, -2.0, 3.0]);
    // The driver falls silent; the tick after takes its last answer.
    assert!(h.step(false).amplifiers);
    let mut ticks = 0;
    loop {
        ticks += 1;
        let s = h.step(false);
        if !s.amplifiers {
            let (f, _) = s.fault.unwrap();
            println!("safe after {ticks} periods without a sensor frame: {f}");
            assert!(f.to_string().contains("driver stalled"), "{f}");
            break;
        }
        assert!(ticks < 10, "never powered down");
    }
    assert_eq!(ticks, 2, "missing 2 periods is the limit, not more");
    let c = h.driver.commands.last().unwrap();
    assert!(
        !c.enable() && c.command == [0.0; 3],
        "enable off, and zero: {c:?}"
    );
    // While it stays silent, switching on is refused with the cause.
    let r = h.command(OperatorCommand::SwitchOn);
    assert!(
        matches!(
            r,
            Some(Refused::Hardware(HardwareFault::DriverStalled { .. }))
        ),
        "{r:?}"
    );
}

#[test]
fn the_estop_latches_and_nothing_on_the_network_clears_it() {
    let mut h = start("estop", [0; 3]);
    h.switch_on();
    h.driver.flags |= sensor_flags::ESTOP;
    h.step(true);
    let s = h.step(true);
    assert!(!s.amplifiers);
    assert_eq!(
        s.fault.unwrap().0,
        Fault::Hardware(HardwareFault::EmergencyStop)
    );
    // The partner's frames, a new link, and the operator's switch-on: none clears it.
    for _ in 0..3 {
        h.inbound.push(Inbound::LinkUp).unwrap();
        h.inbound.push(Inbound::Remote((true, true))).unwrap();
        assert_eq!(
            h.command(OperatorCommand::SwitchOn),
            Some(Refused::Hardware(HardwareFault::EmergencyStop))
        );
        let s = h.step(true);
        assert!(!s.amplifiers && s.fault.is_some());
    }
    // Released: still latched until the operator switches on again.
    h.driver.flags &= !sensor_flags::ESTOP;
    for _ in 0..5 {
        let s = h.step(true);
        assert!(!s.amplifiers);
        assert_eq!(
            s.fault.unwrap().0,
            Fault::Hardware(HardwareFault::EmergencyStop)
        );
    }
    assert_eq!(h.command(OperatorCommand::SwitchOn), None);
    assert!(h.step(true).amplifiers);
}

#[test]
fn a_wrapped_encoder_is_refused_and_stays_refused() {
    // Joint 1 powered up one revolution off: 360° + 10°, outside ±200°.
    let rev = DEFAULT_COUNTS_PER_REV as i64;
    let mut h = start("wrap", [0, rev + rev / 36, 0]);
    for _ in 0..5 {
        h.step(true);
    }
    h.inbound.push(Inbound::LinkUp).unwrap();
    let r = h.command(OperatorCommand::SwitchOn);
    assert_eq!(
        r,
        Some(Refused::Hardware(HardwareFault::EncoderWrapped {
            joint: 1
        }))
    );
    assert!(r.unwrap().to_string().contains("joint 1's encoder wrapped"));
    // The reading coming back into range does not make the joint trusted again.
    h.driver.counts = [0; 3];
    for _ in 0..5 {
        h.step(true);
    }
    assert!(h.command(OperatorCommand::SwitchOn).is_some());
    assert!(!h.step(true).amplifiers);
}

/// Powers down within the tick after `break_it` spoils the driver's answer
/// (the answer to tick k is read at tick k + 1); returns the fault.
fn safe_after(h: &mut Harness, break_it: impl Fn(&mut Harness) -> Status) -> (Fault, u32) {
    h.switch_on();
    for ticks in 1..=3 {
        let s = break_it(h);
        if !s.amplifiers {
            let c = h.driver.commands.last().copied().unwrap();
            h.step(true);
            let c2 = h.driver.commands.last().copied().unwrap();
            assert!(!c.enable() || !c2.enable(), "the enable line drops");
            return (s.fault.unwrap().0, ticks);
        }
    }
    panic!("still powered 3 ticks after the fault");
}

#[test]
fn an_amplifier_not_ready_powers_down_at_once() {
    let mut h = start("amp", [0; 3]);
    let (f, ticks) = safe_after(&mut h, |h| {
        h.driver.flags &= !sensor_flags::AMP_READY;
        h.step(true)
    });
    println!("safe {ticks} ticks after the driver reported not ready: {f}");
    assert_eq!(f, Fault::Hardware(HardwareFault::AmplifierNotReady));
    assert!(ticks <= 2, "{ticks}");
    assert_eq!(
        h.command(OperatorCommand::SwitchOn),
        Some(Refused::Hardware(HardwareFault::AmplifierNotReady))
    );
}

#[test]
fn a_malformed_sensor_frame_powers_down_at_once() {
    let mut h = start("bad", [0; 3]);
    let (f, ticks) = safe_after(&mut h, |h| {
        h.now_us += 1000;
        let t = TickTime {
            late: Duration::ZERO,
            elapsed: PERIOD,
            skipped: 0,
        };
        h.node.step(t, h.now_us, false);
        h.driver.answer_malformed();
        *h.status.read()
    });
    println!("safe {ticks} ticks after a malformed frame: {f}");
    assert_eq!(f, Fault::Hardware(HardwareFault::BadFrame));
    assert!(ticks <= 2, "{ticks}");
}

/// The time between readings comes from the driver's stamps
/// (`driver_time_ns`), not from the daemon's ticks: a frame after a stall
/// spans the stall; a poll that finds nothing new reads the previous frame
/// again (interval 0); the first frame falls back to the tick's own time
/// (`None`), and a stamp this host's clock cannot have made (ahead of it,
/// not increasing) to the daemon's time between the polls that took the
/// frames.
#[test]
fn the_readings_interval_is_the_difference_of_the_driver_stamps() {
    use teleop_control::station::FollowerHardware;
    let h = start("stamps", [0; 3]);
    let Harness {
        driver, _dir: dir, ..
    } = h;
    let daemon = dir.0.join("stamps-daemon.sock");
    let cal = Calibration::identity([-200.0; 3], [200.0; 3], [1.0; 3]);
    let mut ext = External::open(&dir.0.join("driver.sock"), &daemon, cal, 50).unwrap();
    let now = u64::try_from(teleop_runtime::clock::monotonic_ns().unwrap()).unwrap();
    let mut seq = 0;
    let mut send = |stamp: u64| {
        seq += 1;
        let f = SensorFrame {
            flags: sensor_flags::AMP_READY,
            driver_seq: seq,
            driver_time_ns: stamp,
            ..SensorFrame::default()
        };
        let mut out = [0u8; 144];
        let k = f.encode(&mut out);
        driver.socket.send_to(&out[..k], &daemon).unwrap();
    };
    let interval = |ext: &mut External| {
        ext.poll().unwrap();
        ext.read().interval
    };
    send(now - 30_000_000);
    assert_eq!(interval(&mut ext), None, "the first frame");
    assert_eq!(interval(&mut ext), Some(0.0), "nothing new");
    send(now - 4_000_000);
    let gap = interval(&mut ext).unwrap();
    assert!((gap - 0.026).abs() < 1e-12, "{gap}");
    let polled = |i: Option<f64>| i.is_some_and(|s| (0.0..1.0).contains(&s) && s != 0.026);
    send(now + 5_000_000_000);
    let i = interval(&mut ext);
    assert!(polled(i), "a stamp from the future: {i:?}");
    send(now);
    let i = interval(&mut ext);
    assert!(polled(i), "a stamp not increasing: {i:?}");
}
