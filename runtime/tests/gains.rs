//! A run-time gain change (`POST /gains`, `PROTOCOL.md` §10) between the
//! two daemons' control threads (`Node` with `LeaderSim` / `FollowerSim`)
//! in simulated time over a one-tick link, in `ee-contact`: the change is
//! agreed, both sides ramp with the same values, and the leader's torque
//! moves smoothly. The same run without the change is the baseline: the
//! simulation is deterministic, so the difference between the two torque
//! series is what the change did, tick by tick.

use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_runtime::bridge::{
    CommandRequest, Inbound, LogEvent, OperatorCommand, Outbound, Signals, Status,
};
use teleop_runtime::config::SimConfig;
use teleop_runtime::gains::GainRequest;
use teleop_runtime::node::{Node, Ports, Side, TickTime, Timing};
use teleop_runtime::scenario;
use teleop_runtime::sides::{FollowerSim, LeaderSim};

const PERIOD: Duration = Duration::from_millis(1);

struct End<S: Side> {
    node: Node<S>,
    inbound: rtrb::Producer<Inbound<S::Remote>>,
    commands: rtrb::Producer<CommandRequest>,
    outbound: rtrb::Consumer<Outbound<S::Local>>,
    log: rtrb::Consumer<LogEvent>,
    status: triple_buffer::Output<Status>,
    seq: u64,
}

fn end<S: Side>(side: S) -> End<S> {
    let (in_tx, in_rx) = rtrb::RingBuffer::new(1024);
    let (cmd_tx, cmd_rx) = rtrb::RingBuffer::new(16);
    let (out_tx, out_rx) = rtrb::RingBuffer::new(1024);
    let (log_tx, log_rx) = rtrb::RingBuffer::new(1024);
    let (status_in, status_out) = triple_buffer::triple_buffer(&Status::default());
    let ports = Ports {
        inbound: in_rx,
        commands: cmd_rx,
        outbound: out_tx,
        signals: Arc::new(Signals::default()),
        wake: None,
        log: log_tx,
        status: status_in,
        truth: None,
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
}

/// What crosses the link, as the session loop maps it.
fn deliver<L: Copy>(out: &mut rtrb::Consumer<Outbound<L>>, into: &mut rtrb::Producer<Inbound<L>>) {
    while let Ok(m) = out.pop() {
        let m = match m {
            Outbound::State(s) => Inbound::Remote(s),
            Outbound::GainProposal(p) => Inbound::GainProposal(p),
            Outbound::GainAnswer { id, verdict } => Inbound::GainAnswer { id, verdict },
            Outbound::GainStart { id, start_us } => Inbound::GainStart { id, start_us },
        };
        into.push(m).unwrap();
    }
}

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
        deliver(&mut self.leader.outbound, &mut self.follower.inbound);
        deliver(&mut self.follower.outbound, &mut self.leader.inbound);
        while self.leader.log.pop().is_ok() {}
        while self.follower.log.pop().is_ok() {}
    }

    fn steps(&mut self, n: u32) {
        for _ in 0..n {
            self.step();
        }
    }

    /// Switch on, Read on both, until both teleoperate.
    fn teleoperate(&mut self) {
        self.steps(5);
        self.leader.command(OperatorCommand::SwitchOn);
        self.follower.command(OperatorCommand::SwitchOn);
        self.steps(5);
        self.leader.command(OperatorCommand::Read);
        self.steps(5);
        self.follower.command(OperatorCommand::Read);
        for _ in 0..20_000 {
            self.step();
            if self.leader.status().teleoperating && self.follower.status().teleoperating {
                return;
            }
        }
        panic!("teleoperation did not start: {:?}", self.follower.status());
    }
}

fn lower() -> GainRequest {
    GainRequest {
        force_gain: Some([0.005; 3]),
        target_stiffness: Some([2.0; 3]),
        ..GainRequest::default()
    }
}

/// Teleoperate for `before` ticks, ask for `req` (if any), run `after`
/// ticks; the leader's torque command per tick from the request on.
fn run(req: Option<GainRequest>, before: u32, after: u32) -> (Vec<[f64; 3]>, Pair) {
    let mut p = Pair::new(&SimConfig::default());
    p.teleoperate();
    p.steps(before);
    if let Some(r) = req {
        p.leader.command(OperatorCommand::Gains(r));
    }
    let mut torque = Vec::new();
    for _ in 0..after {
        p.step();
        let (l, f) = (p.leader.status(), p.follower.status());
        assert!(l.teleoperating && f.teleoperating, "{:?}", f.fault);
        torque.push(l.joints.command);
    }
    (torque, p)
}

#[test]
fn a_change_is_agreed_ramped_on_both_sides_and_never_steps_the_torque() {
    let (after, before) = (1600, 3000);
    let (base, _) = run(None, before, after);
    let (changed, mut p) = run(Some(lower()), before, after);
    let (l, f) = (p.leader.status(), p.follower.status());
    let (lg, fg) = (l.gains.unwrap(), f.gains.unwrap());
    assert_eq!(
        l.gains_ack.1, None,
        "the request was settled without a refusal"
    );
    assert_eq!(lg.current.force_gain, [0.005; 3]);
    assert_eq!(lg.current, fg.current, "the two sides disagree");
    assert_eq!((lg.changes, fg.changes, lg.progress), (1, 1, 1.0));
    // What the change did to the leader's torque, tick by tick.
    let d: Vec<[f64; 3]> = base
        .iter()
        .zip(&changed)
        .map(|(a, b)| [0, 1, 2].map(|j| b[j] - a[j]))
        .collect();
    let (mut largest, mut largest_step) = (0.0f64, 0.0f64);
    for w in d.windows(2) {
        for (now, before) in w[1].iter().zip(&w[0]) {
            largest = largest.max(now.abs());
            largest_step = largest_step.max((now - before).abs());
        }
    }
    println!(
        "leader torque: the change moved it by up to {largest:.4} N·m, by at most {largest_step:.5} N·m in one tick"
    );
    assert!(largest > 1e-3, "the change had no effect ({largest} N·m)");
    // A step would put the change's whole first effect into one tick; over
    // the 1 s ramp no tick carries more than a tenth of it.
    assert!(
        largest_step < 0.1 * largest,
        "the torque stepped: {largest_step} N·m in one tick of a {largest} N·m change"
    );
}

#[test]
fn the_follower_refuses_what_its_own_bounds_do_not_allow() {
    let mut cfg = SimConfig::default();
    let mut p = Pair::new(&cfg);
    // A follower with narrower bounds than its leader's.
    cfg.gains.min_force_gain = Some([0.01; 3]);
    let sc = scenario::find("ee-contact").unwrap();
    p.follower = end(FollowerSim::new(&cfg, &sc, "<test>").unwrap());
    p.teleoperate();
    let seq = p.leader.command(OperatorCommand::Gains(lower()));
    p.steps(20);
    let (l, f) = (p.leader.status(), p.follower.status());
    let why = l.gains_ack.1.map(|r| r.to_string()).unwrap_or_default();
    assert_eq!(l.gains_ack.0, seq);
    assert!(why.contains("the follower refused"), "{why}");
    assert!(why.contains("leader.force_gain`[0]"), "{why}");
    assert_eq!(l.gains.unwrap().current.force_gain, [0.02; 3]);
    assert_eq!(f.gains.unwrap().current.force_gain, [0.02; 3]);
    assert!(l.teleoperating && f.teleoperating);
}

#[test]
fn a_start_the_follower_never_accepted_powers_it_down() {
    let mut p = Pair::new(&SimConfig::default());
    p.teleoperate();
    p.follower
        .inbound
        .push(Inbound::GainStart {
            id: 7,
            start_us: p.now_us,
        })
        .unwrap();
    p.steps(2);
    let f = p.follower.status();
    assert!(!f.amplifiers, "{f:?}");
    let cause = f.fault.map(|(c, _)| c.to_string()).unwrap_or_default();
    assert!(cause.contains("gain change not agreed"), "{cause}");
}
#[test]
fn a_gain_request_older_than_half_a_second_is_refused_not_proposed() {
    let mut p = Pair::new(&SimConfig::default());
    p.teleoperate();
    p.steps(600);
    // Two queued behind a stall: each is refused, and keeps its own verdict.
    let first = p.leader.seq + 1;
    for seq in [first, first + 1] {
        p.leader
            .commands
            .push(CommandRequest {
                seq,
                command: OperatorCommand::Gains(lower()),
                issued_us: Some(p.now_us - 600_000),
            })
            .unwrap();
    }
    p.leader.seq = first + 1;
    p.steps(3);
    let l = p.leader.status();
    let expired = Some(teleop_runtime::gains::GainRefusal::Expired);
    for seq in [first, first + 1] {
        let slot = l.gains_acks[(seq % teleop_runtime::bridge::ACKS as u64) as usize];
        assert_eq!(slot, (seq, expired));
    }
    assert!(!l.gains.is_some_and(|g| g.pending), "nothing proposed");
    assert!(l.teleoperating);
}
