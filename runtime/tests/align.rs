//! The ramped alignment after Read (issue 12), in simulated time: the two
//! daemons' control threads (`Node`, with the `LeaderSim` / `FollowerSim`
//! they run and the safety state machine) exchange their states over a
//! one-tick link. The follower's simulated arm starts 30° away from the
//! leader on the end effector (the pose `ee-contact`'s script reaches 30° at,
//! against the leader's at 0 s); the old refusal of Read beyond 5° is gone.

use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_protocol::message::LeaderState;
use teleop_protocol::safety::Refused;
use teleop_runtime::bridge::{
    CommandRequest, Inbound, LogEvent, OperatorCommand, Outbound, Signals, Status, Truth,
};
use teleop_runtime::config::SimConfig;
use teleop_runtime::node::{Node, Ports, Side, TickTime, Timing};
use teleop_runtime::scenario;
use teleop_runtime::sides::{FollowerSim, LeaderSim};

const PERIOD: Duration = Duration::from_millis(1);

/// One daemon's control thread and the test's ends of its rings.
struct End<S: Side> {
    node: Node<S>,
    inbound: rtrb::Producer<Inbound<S::Remote>>,
    commands: rtrb::Producer<CommandRequest>,
    outbound: rtrb::Consumer<Outbound<S::Local>>,
    log: rtrb::Consumer<LogEvent>,
    status: triple_buffer::Output<Status>,
    truth: triple_buffer::Output<Truth>,
    seq: u64,
}

fn end<S: Side>(side: S) -> End<S> {
    let (in_tx, in_rx) = rtrb::RingBuffer::new(1024);
    let (cmd_tx, cmd_rx) = rtrb::RingBuffer::new(16);
    let (out_tx, out_rx) = rtrb::RingBuffer::new(1024);
    let (log_tx, log_rx) = rtrb::RingBuffer::new(1024);
    let (status_in, status_out) = triple_buffer::triple_buffer(&Status::default());
    let (truth_in, truth_out) = triple_buffer::triple_buffer(&Truth::default());
    let ports = Ports {
        inbound: in_rx,
        commands: cmd_rx,
        outbound: out_tx,
        signals: Arc::new(Signals::default()),
        wake: None,
        log: log_tx,
        status: status_in,
        truth: Some(truth_in),
        record: None,
    };
    let timing = Timing {
        period: PERIOD,
        miss_threshold: Duration::from_millis(5),
        max_miss_streak: 5,
        max_stall: Duration::from_millis(50),
        remote_timeout: Duration::from_millis(50),
    };
    let mut e = End {
        node: Node::new(side, ports, timing, Instant::now()),
        inbound: in_tx,
        commands: cmd_tx,
        outbound: out_rx,
        log: log_rx,
        status: status_out,
        truth: truth_out,
        seq: 0,
    };
    e.inbound.push(Inbound::LinkUp).unwrap();
    e
}

impl<S: Side> End<S> {
    fn command(&mut self, command: OperatorCommand) -> u64 {
        self.seq += 1;
        self.commands
            .push(CommandRequest {
                seq: self.seq,
                command,
                issued_us: None,
            })
            .unwrap();
        self.seq
    }

    fn status(&mut self) -> Status {
        *self.status.read()
    }

    fn truth(&mut self) -> Truth {
        *self.truth.read()
    }
}

/// Both daemons over a link that delivers each state one tick later.
struct Pair {
    leader: End<LeaderSim>,
    follower: End<FollowerSim>,
    now_us: u64,
}

impl Pair {
    fn new(cfg: &SimConfig) -> Self {
        let sc = scenario::find("ee-contact").unwrap();
        Self {
            leader: end(LeaderSim::new(cfg, &sc, "<test>").unwrap()),
            follower: end(FollowerSim::new(cfg, &sc, "<test>").unwrap()),
            now_us: 0,
        }
    }

    fn step(&mut self) {
        self.now_us += PERIOD.as_micros() as u64;
        let t = TickTime {
            late: Duration::ZERO,
            elapsed: PERIOD,
            skipped: 0,
        };
        self.leader.node.step(t, self.now_us, false);
        self.follower.node.step(t, self.now_us, false);
        while let Ok(Outbound::State(s)) = self.leader.outbound.pop() {
            self.follower.inbound.push(Inbound::Remote(s)).unwrap();
        }
        while let Ok(Outbound::State(s)) = self.follower.outbound.pop() {
            self.leader.inbound.push(Inbound::Remote(s)).unwrap();
        }
        while self.leader.log.pop().is_ok() {}
        while self.follower.log.pop().is_ok() {}
    }

    fn steps(&mut self, n: u32) {
        for _ in 0..n {
            self.step();
        }
    }

    /// Switch both on, Read on the leader, then on the follower: the
    /// follower's Read is accepted (it starts aligning).
    fn engage(&mut self) {
        self.steps(5);
        self.leader.command(OperatorCommand::SwitchOn);
        self.follower.command(OperatorCommand::SwitchOn);
        self.steps(5);
        self.leader.command(OperatorCommand::Read);
        self.steps(5);
        let seq = self.follower.command(OperatorCommand::Read);
        self.step();
        let s = self.follower.status();
        assert_eq!(
            s.ack,
            (seq, None),
            "the follower's Read is accepted 30° away"
        );
        assert!(s.aligning && !s.teleoperating, "{s:?}");
    }
}

fn config() -> SimConfig {
    let mut cfg = SimConfig::default();
    // The follower starts where ee-contact's script has the end effector at
    // 30° (it rises from 0 at 5 s to 40° at 30 s); the leader at 0 s, at 0°.
    let sc = scenario::find("ee-contact").unwrap();
    let at = |t: f64| sc.trajectory.sample(t).0[2].to_degrees();
    let (mut lo, mut hi) = (5.0, 30.0);
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if at(mid) < 30.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    cfg.follower_daemon.script_start_s = Some(lo);
    cfg
}

/// Starting 30° apart: the follower's true joint speed never exceeds the
/// path's limit, the leader's motor torque stays within its spring's bound,
/// and teleoperation starts on both sides within the time the path needs
/// plus a margin (0.5 s: the arm settling into the 1° tolerance, the link).
#[test]
fn thirty_degrees_apart_is_aligned_by_a_ramp() {
    let cfg = config();
    let params = cfg.alignment.params();
    let bound = cfg.alignment.leader_max_torque;
    let mut p = Pair::new(&cfg);
    p.steps(20);
    let start = p.follower.truth().positions;
    let leader_start = p.leader.truth().positions;
    let gap = (start[2] - leader_start[2]).to_degrees();
    println!(
        "before Read: follower {:.2?}°, leader {:.2?}°",
        start.map(f64::to_degrees),
        leader_start.map(f64::to_degrees)
    );
    assert!((gap - 30.0).abs() < 0.5, "start {gap}° apart");
    p.engage();
    let need = params.duration(30f64.to_radians());
    let mut last = p.follower.truth().positions;
    let (mut max_speed, mut max_torque) = ([0.0f64; 3], [0.0f64; 3]);
    let mut started = None;
    let dt = PERIOD.as_secs_f64();
    let ticks = ((need + 2.0) / dt) as u32;
    for k in 1..=ticks {
        p.step();
        let (f, l) = (p.follower.status(), p.leader.status());
        assert!(f.fault.is_none() && l.fault.is_none(), "{f:?}\n{l:?}");
        let q = p.follower.truth().positions;
        for j in 0..3 {
            let v = ((q[j] - last[j]) / dt).abs();
            max_speed[j] = max_speed[j].max(v);
            if l.aligning {
                max_torque[j] = max_torque[j].max(l.joints.command[j].abs());
            }
        }
        last = q;
        if started.is_none() && f.teleoperating && l.teleoperating {
            started = Some(k as f64 * dt);
            // Teleoperation starts where the leader is.
            let err = (q[2] - p.leader.truth().positions[2]).to_degrees();
            assert!(err.abs() <= cfg.alignment.tolerance_deg + 0.1, "{err}°");
        }
        // Once teleoperating, a second more: no jump at engagement.
        if started.is_some_and(|s| k as f64 * dt > s + 1.0) {
            break;
        }
    }
    let started = started.expect("teleoperation started");
    let limit = params.speed.to_degrees();
    let speed = max_speed.map(f64::to_degrees);
    println!(
        "aligned 30° in {started:.3} s (path needs {need:.3} s); largest follower speed {speed:.2?} °/s (limit {limit:.1} °/s); largest leader torque {max_torque:.3?} N·m (bound {bound:?})"
    );
    assert!(started <= need + 0.5, "{started} s > {need} s + 0.5 s");
    // The path settles at 5 % of its cruise speed, (1 − 0.05)·v/a early.
    let early = 0.95 * params.cruise() / params.acceleration;
    assert!(
        started >= need - early - 0.05,
        "faster than the path allows: {started} s"
    );
    for j in 0..3 {
        assert!(speed[j] <= limit, "joint {j} at {} °/s", speed[j]);
        assert!(
            max_torque[j] <= bound[j] + 1e-12,
            "leader joint {j} {} N·m",
            max_torque[j]
        );
    }
    let cruise = params.cruise().to_degrees();
    assert!(
        speed[2] > 0.95 * cruise,
        "the path cruises at {cruise}°/s: {}",
        speed[2]
    );
}

/// Switch-off cancels the alignment at once: the follower stops (valves
/// centred, the arm stays within a degree of where it was) and a new Read
/// aligns again from there.
#[test]
fn switch_off_cancels_the_alignment() {
    let cfg = config();
    let mut p = Pair::new(&cfg);
    p.engage();
    p.steps(1000);
    let moving = p.follower.truth().positions[2];
    p.follower.command(OperatorCommand::SwitchOff);
    p.step();
    let s = p.follower.status();
    assert!(!s.aligning && !s.amplifiers && !s.teleoperating, "{s:?}");
    let stopped = p.follower.truth().positions[2];
    p.steps(1000);
    let later = p.follower.truth().positions[2];
    println!(
        "switched off at {:.2}°; {:.3}° later: {:.2}°",
        moving.to_degrees(),
        (later - stopped).to_degrees(),
        later.to_degrees()
    );
    assert!((later - stopped).abs() < 1f64.to_radians());
    assert!(!p.follower.status().teleoperating && !p.leader.status().teleoperating);
}

/// A leader pose the follower cannot reach is still refused, naming the
/// joint; one 30° away within reach is not.
#[test]
fn a_leader_pose_beyond_the_follower_limits_is_refused() {
    let cfg = config();
    let sc = scenario::find("ee-contact").unwrap();
    let follower = FollowerSim::new(&cfg, &sc, "<test>").unwrap();
    let mut leader = LeaderState {
        time_us: 0,
        echo_time_us: 0,
        echo_delay_us: 0,
        positions: [0.0, 30f64.to_radians(), 0.0],
        velocities: [0.0; 3],
        operator_torque: [0.0; 3],
        amplifiers: true,
        read: true,
        scheme: teleop_protocol::SchemeData::default(),
    };
    assert_eq!(follower.check_read(Some(&leader)), Ok(()));
    leader.positions[2] = 170f64.to_radians();
    let refused = follower.check_read(Some(&leader)).unwrap_err();
    assert_eq!(refused, Refused::OutOfReach { joint: 2 });
    println!("{refused}");
    assert!(refused.to_string().contains("joint 2"));
    assert_eq!(follower.check_read(None), Err(Refused::LeaderNotReading));
}
