//! The control tick does not allocate: both stations and both plants, a
//! daemon's whole control loop with recording on, and the `external`
//! backend's exchange with a driver, run under a counting global allocator.
//!
//! Only allocations made by the test's own thread are counted (the test
//! harness's threads may allocate at any time).
#![allow(unsafe_code)] // a GlobalAlloc implementation is unsafe by definition

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};
use teleop::config::SimConfig;
use teleop::scenario;
use teleop::sim::Setup;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

/// The allocations this thread makes while `f` runs.
fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.load(Ordering::SeqCst) - before
}

fn count() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    }
}

// SAFETY: forwards to the system allocator unchanged, only counting calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn lockstep_ticks_do_not_allocate() {
    // Contact scenario with sensor noise: exercises the wall, the noise
    // sources and every branch of the laws.
    let cfg = SimConfig::parse(
        "[plant.pressure_sensor]\nrange = 25e6\nbits = 12\nnoise_std = 20000.0\ntime_constant = 0.001\n[plant.encoder]\ncounts_per_rev = 131072\nnoise_std_deg = 0.002\n",
        "<test>",
    )
    .unwrap();
    let sc = scenario::find("ee-contact").unwrap();
    let mut setup = Setup::new(&cfg, &sc, "<test>").unwrap();
    let dt = setup.period();
    for k in 0..10 {
        setup.step(k as f64 * dt).unwrap();
    }
    let mut contact = false;
    let n = allocations_during(|| {
        for k in 10..120_000 {
            let s = setup.step(k as f64 * dt).unwrap();
            contact |= s.tau_e[2] > 0.0;
        }
    });
    assert!(contact, "the run must reach the wall");
    assert_eq!(n, 0, "the tick allocated {n} times");
}

/// A side that delegates to the real one and counts the control thread's
/// allocations once teleoperation runs, until the node stops.
struct Counted<S> {
    inner: S,
    ticks: u32,
}

impl<S: teleop_runtime::node::Side> teleop_runtime::node::Side for Counted<S> {
    type Local = S::Local;
    type Remote = S::Remote;
    const SIDE: teleop_protocol::safety::Side = S::SIDE;
    fn partner_flags(r: &S::Remote) -> (bool, bool) {
        S::partner_flags(r)
    }
    fn echo(r: &S::Remote) -> Option<(u64, u64)> {
        S::echo(r)
    }
    fn sent_us(r: &S::Remote) -> Option<u64> {
        S::sent_us(r)
    }
    fn set_amplifiers(&mut self, on: bool) {
        self.inner.set_amplifiers(on)
    }
    fn set_teleoperation(&mut self, on: bool) {
        self.inner.set_teleoperation(on)
    }
    fn check_read(&self, r: Option<&S::Remote>) -> Result<(), teleop_protocol::safety::Refused> {
        self.inner.check_read(r)
    }
    fn gains(
        &self,
    ) -> Option<(
        teleop_runtime::config::GainBounds,
        teleop_protocol::message::Gains,
    )> {
        self.inner.gains()
    }
    fn set_gains(
        &mut self,
        g: &teleop_protocol::message::Gains,
    ) -> Result<(), teleop_control::ControlError> {
        self.inner.set_gains(g)
    }
    fn tick(
        &mut self,
        r: Option<&S::Remote>,
        t: teleop_runtime::node::TickInput,
    ) -> Result<S::Local, teleop_control::station::Fault> {
        if t.mode == teleop_runtime::node::Mode::Teleoperate {
            self.ticks += 1;
            // from the second teleoperation tick on: the whole loop, not just the station
            if self.ticks == 2 {
                COUNTING.with(|c| c.set(true));
            }
        }
        self.inner.tick(r, t)
    }
    fn emergency_stop(&mut self) {
        COUNTING.with(|c| c.set(false));
        self.inner.emergency_stop()
    }
    fn joints(&self) -> teleop_runtime::bridge::Joints {
        self.inner.joints()
    }
    fn truth(&self) -> Option<teleop_runtime::bridge::Truth> {
        self.inner.truth()
    }
}

#[test]
fn six_dof_lockstep_ticks_do_not_allocate() {
    // Writing on the stiff surface with 50 ms delay: the clutch's start-up,
    // the 8-solution IK, TSMCSPO on six joints, Table 4.3, the contact and
    // the delayed links, with the layer and the estimation observer's pole
    // scheduled on the contact (both retuned every tick as the estimate
    // rises). The datasheet model keeps the set-up short.
    let cfg = SimConfig::parse(
        "[cartesian]\nidentification = \"datasheet\"\ncontact_boundary_layer_rad_s = 50.0\n\
         contact_force_n = [3.0, 8.0]\ncontact_release_mm_s = 5.0\n\
         contact_estimation_pole_rad_s = 90.0\n",
        "<test>",
    )
    .unwrap();
    let sc = teleop_runtime::cartesian::scenario::find("crs-writing-50ms").unwrap();
    let mut setup = teleop::cartesian_sim::Setup::new(&cfg, &sc, "<test>").unwrap();
    let dt = setup.period();
    for k in 0..10 {
        setup.step(k as f64 * dt).unwrap();
    }
    let mut contact = false;
    let n = allocations_during(|| {
        for k in 10..2500 {
            let s = setup.step(k as f64 * dt).unwrap();
            contact |= s.wrench[2] > 0.0;
        }
    });
    assert!(contact, "the run must reach the surface");
    assert_eq!(n, 0, "the 6-DOF tick allocated {n} times");
}

#[test]
fn daemon_control_loop_does_not_allocate() {
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;
    use std::time::{Duration, Instant};
    use teleop_protocol::message::FollowerState;
    use teleop_runtime::bridge::{CommandRequest, Inbound, OperatorCommand, Status, Truth};
    use teleop_runtime::node::{Node, Ports, Timing, Waker};

    let cfg = SimConfig::default();
    let sc = scenario::find("ee-contact").unwrap();
    let side = Counted {
        inner: teleop_runtime::sides::LeaderSim::new(&cfg, &sc, "<test>").unwrap(),
        ticks: 0,
    };
    let (mut in_tx, in_rx) = rtrb::RingBuffer::new(64);
    let (mut cmd_tx, cmd_rx) = rtrb::RingBuffer::new(64);
    let (out_tx, mut out_rx) = rtrb::RingBuffer::new(8192);
    let (log_tx, _log_rx) = rtrb::RingBuffer::new(1024);
    let (status_in, mut status) = triple_buffer::triple_buffer(&Status::default());
    let (truth_in, _truth) = triple_buffer::triple_buffer(&Truth::default());
    // The wake-up of the network task is part of the loop under test.
    let (waker, wake_rx) = Waker::pair().unwrap();
    // So is the recording: the control thread's push into the ring, with the
    // real writer thread (which may allocate: it is not counted) draining it
    // into an MCAP file.
    let (rec_tx, rec_rx) = teleop_runtime::record::ring();
    let rec_file =
        std::env::temp_dir().join(format!("teleop-no-alloc-{}.mcap", std::process::id()));
    let recorder = teleop_runtime::record::Recorder::start(
        teleop_runtime::record::Recorder::create(&rec_file).unwrap(),
        &rec_file,
        vec![teleop_runtime::record::Source {
            side: teleop_protocol::safety::Side::Leader,
            records: rec_rx,
            link: None,
            session: teleop_runtime::record::SessionInfo::new(
                &cfg,
                teleop_protocol::safety::Side::Leader,
                "real",
                0,
            ),
        }],
    )
    .unwrap();
    let ports = Ports {
        inbound: in_rx,
        commands: cmd_rx,
        outbound: out_tx,
        signals: Arc::new(teleop_runtime::bridge::Signals::default()),
        wake: Some(waker),
        log: log_tx,
        status: status_in,
        truth: Some(truth_in),
        record: Some(rec_tx),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let timing = Timing {
        period: Duration::from_millis(1),
        miss_threshold: Duration::from_secs(10),
        max_miss_streak: 1000,
        max_stall: Duration::from_secs(10),
        remote_timeout: Duration::from_secs(10),
    };
    let node = Node::new(side, ports, timing, Instant::now());
    let s = stop.clone();
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let thread = std::thread::spawn(move || node.run(s));
    let partner = FollowerState {
        time_us: 0,
        echo_delay_us: 0,
        echo_time_us: 0,
        positions: [0.0; 3],
        perturbation: [0.0; 3],
        reaction_torque: [5.0; 3],
        amplifiers: true,
        read: true,
        scheme: teleop_protocol::SchemeData::default(),
    };
    in_tx.push(Inbound::LinkUp).unwrap();
    in_tx.push(Inbound::Remote(partner)).unwrap();
    cmd_tx
        .push(CommandRequest {
            seq: 1,
            command: OperatorCommand::SwitchOn,
            issued_us: None,
        })
        .unwrap();
    cmd_tx
        .push(CommandRequest {
            seq: 2,
            command: OperatorCommand::Read,
            issued_us: None,
        })
        .unwrap();
    let t = Instant::now();
    while !status.read().teleoperating {
        assert!(t.elapsed() < Duration::from_secs(10), "no teleoperation");
        std::thread::sleep(Duration::from_millis(1));
    }
    // A run-time gain change (POST /gains) ramps inside the loop under test.
    cmd_tx
        .push(CommandRequest {
            seq: 3,
            command: OperatorCommand::Gains(teleop_runtime::gains::GainRequest {
                force_gain: Some([0.01; 3]),
                ..Default::default()
            }),
            issued_us: None,
        })
        .unwrap();
    // keep the partner's state flowing for ~0.5 s of 1 kHz ticks
    for _ in 0..500 {
        // a full ring only drops a state; the loop under test goes on
        let _state_dropped_if_full = in_tx.push(Inbound::Remote(partner));
        while let Ok(m) = out_rx.pop() {
            if let teleop_runtime::bridge::Outbound::GainProposal(p) = m {
                in_tx
                    .push(Inbound::GainAnswer {
                        id: p.id,
                        verdict: teleop_protocol::GainVerdict::Accepted,
                    })
                    .unwrap();
            }
        }
        let mut b = [0u8; 64];
        while wake_rx.recv(&mut b).is_ok() {}
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(status.read().teleoperating);
    let gains = status.read().gains.unwrap();
    assert_eq!(gains.changes, 1, "the gain change did not start: {gains:?}");
    assert!(gains.progress > 0.0, "{gains:?}");
    stop.store(true, Ordering::SeqCst);
    thread.join().unwrap();
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert!(status.read().loop_stats.period.count > 300);
    assert_eq!(status.read().dropped_records, Some(0));
    let written = recorder.finish().unwrap();
    std::fs::remove_file(&rec_file).ok();
    assert!(written > 300, "{written} records written");
    assert_eq!(
        after - before,
        0,
        "the control loop allocated {} times",
        after - before
    );
}

#[test]
fn the_external_exchange_does_not_allocate() {
    use std::os::unix::net::UnixDatagram;
    use teleop_runtime::hardware::frame::{CommandFrame, SensorFrame};
    use teleop_runtime::hardware::{Calibration, External};
    let dir = std::env::temp_dir().join(format!("teleop-no-alloc-hw-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let driver = UnixDatagram::bind(dir.join("driver.sock")).unwrap();
    driver.set_nonblocking(true).unwrap();
    let cal = Calibration::identity([-200.0; 3], [200.0; 3], [10.0; 3]);
    let mut ext =
        External::open(&dir.join("driver.sock"), &dir.join("daemon.sock"), cal, 2).unwrap();
    ext.set_enable(true);
    let answer = |seq: u64| {
        let mut b = [0u8; 64];
        while let Ok((n, from)) = driver.recv_from(&mut b) {
            CommandFrame::decode(&b[..n]).unwrap();
            let f = SensorFrame {
                flags: teleop_runtime::hardware::frame::sensor_flags::AMP_READY,
                driver_seq: seq,
                counts: [seq as i64, 0, 0],
                ..SensorFrame::default()
            };
            let mut out = [0u8; 144];
            let k = f.encode(&mut out);
            driver.send_to_addr(&out[..k], &from).unwrap();
        }
    };
    exchange_allocates_nothing(&mut ext, answer);
    std::fs::remove_dir_all(&dir).ok();
}

/// 2000 ticks of the daemon's share of the exchange (poll, write), counted;
/// the driver's `answer` to each runs in this thread too, not counted.
fn exchange_allocates_nothing(
    ext: &mut teleop_runtime::hardware::External,
    mut answer: impl FnMut(u64),
) {
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for seq in 1..2000 {
        COUNTING.with(|c| c.set(true));
        let health = ext.poll();
        ext.write_si([0.1, 0.2, 0.3]);
        COUNTING.with(|c| c.set(false));
        if seq > 2 {
            assert_eq!(health, Ok(()));
        }
        answer(seq);
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert_eq!(ext.latest().driver_seq, 1998);
    assert_eq!(
        after - before,
        0,
        "the exchange allocated {} times",
        after - before
    );
}

#[test]
fn the_shared_memory_exchange_does_not_allocate() {
    use teleop_runtime::hardware::frame::{sensor_flags, CommandFrame, SensorFrame};
    use teleop_runtime::hardware::shm::{Role, ShmLink};
    use teleop_runtime::hardware::{Calibration, External};
    let file = std::env::temp_dir().join(format!("teleop-no-alloc-shm-{}", std::process::id()));
    let _ = std::fs::remove_file(&file);
    let cal = Calibration::identity([-200.0; 3], [200.0; 3], [10.0; 3]);
    let mut ext = External::open_shm(&file, cal, 2).unwrap();
    let mut driver = ShmLink::open(&file, Role::Driver).unwrap();
    ext.set_enable(true);
    exchange_allocates_nothing(&mut ext, |seq| {
        let mut b = [0u8; 48];
        let n = driver.take(&mut b).expect("the daemon's command");
        CommandFrame::decode(&b[..n]).unwrap();
        let f = SensorFrame {
            flags: sensor_flags::AMP_READY,
            driver_seq: seq,
            counts: [seq as i64, 0, 0],
            ..SensorFrame::default()
        };
        let mut out = [0u8; 144];
        let k = f.encode(&mut out);
        driver.publish(&out[..k]);
    });
    std::fs::remove_file(&file).ok();
}
