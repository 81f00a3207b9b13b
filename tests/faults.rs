//! Fault injection at the follower station, in simulated time: the daemon's
//! own follower side (the station and the simulated hydraulic arm of
//! `backend = "sim"`) driven tick by tick while a leader holds a pose, with a
//! failed sensor or controller injected at a known tick. Each test asserts that
//! the station writes its safe command (valves centred, base torque zero, which
//! the daemon turns into amplifiers off in the same tick) and prints how many
//! ticks after the injection that happened.

use nalgebra::Vector3;
use teleop::config::SimConfig;
use teleop::scenario;
use teleop_control::follower::LeaderState;
use teleop_control::hydraulic::ForceLoop;
use teleop_control::station::{
    Fault, FollowerActuation, FollowerHardware, FollowerSensors, FollowerStation,
};
use teleop_runtime::assemble::{follower_station, joint_limits};
use teleop_sim::HydraulicArm;

/// What to do to the arm's sensors from tick `at` on.
#[derive(Clone, Copy)]
enum Injection {
    /// The link-2 piston-side transducer reads 0 Pa (a dead 0-10 V sensor).
    DeadTransducer,
    /// The link-2 piston-side transducer keeps its last reading.
    StuckTransducer,
    /// The leader's reference jumps 30° away: a runaway as seen from the arm
    /// (the test sets a 20° limit; the default 45° leaves room for contact).
    ReferenceJump,
    /// The link-2 encoder reads NaN.
    NanEncoder,
}

struct Faulty {
    arm: HydraulicArm,
    tick: u32,
    at: u32,
    injection: Injection,
    frozen: Option<f64>,
}

impl FollowerHardware for Faulty {
    fn read(&mut self) -> FollowerSensors {
        let mut s = self.arm.read();
        if self.tick >= self.at {
            match self.injection {
                Injection::DeadTransducer => s.pressures[0][0] = 0.0,
                Injection::StuckTransducer => {
                    s.pressures[0][0] = *self.frozen.get_or_insert(s.pressures[0][0])
                }
                Injection::NanEncoder => s.positions[1] = f64::NAN,
                Injection::ReferenceJump => {}
            }
        }
        s
    }
    fn write(&mut self, command: &FollowerActuation) {
        self.arm.write(command);
    }
}

/// Run until the station faults; returns (ticks after injection, fault, last actuation).
fn run(injection: Injection, toml: &str) -> (u32, Fault, FollowerActuation) {
    let cfg = SimConfig::parse(toml, "<test>").unwrap();
    let sc = scenario::find("link2-free").unwrap();
    let start = sc.trajectory.sample(20.0).0;
    let mut station: FollowerStation = follower_station(&cfg, start, "<test>").unwrap();
    station.clear_fault();
    let mut hw = Faulty {
        arm: HydraulicArm::new(cfg.plant, None, start, 1),
        tick: 0,
        at: 2000,
        injection,
        frozen: None,
    };
    hw.arm.set_amplifiers(true);
    let dt = cfg.period();
    for _ in 0..20_000 {
        // The operator moves link 2 slowly (10°/s), so the valves are working.
        let t = f64::from(hw.tick) * dt;
        let mut position = start + Vector3::new(0.0, (10f64.to_radians() * t).sin() * 0.3, 0.0);
        let mut velocity = Vector3::new(0.0, 10f64.to_radians() * t.cos() * 0.3, 0.0);
        if matches!(injection, Injection::ReferenceJump) && hw.tick >= hw.at {
            position[1] += 30f64.to_radians();
            velocity[1] = 0.0;
        }
        let leader = LeaderState {
            position,
            velocity,
            operator_torque: Vector3::zeros(),
        };
        let out = station.tick(&mut hw, &leader, dt);
        hw.arm.step(dt);
        if let Some(f) = out.fault {
            assert!(hw.tick >= hw.at, "spurious fault before the injection: {f}");
            return (hw.tick - hw.at, f, out.actuation);
        }
        hw.tick += 1;
    }
    panic!("no fault within 18 s of the injection");
}

fn check(name: &str, injection: Injection, toml: &str, within: u32) -> Fault {
    let (ticks, fault, actuation) = run(injection, toml);
    println!("{name}: safe state {ticks} ticks ({ticks} ms) after the injection: {fault}");
    assert_eq!(
        actuation,
        FollowerActuation::SAFE,
        "the safe command was written"
    );
    assert!(ticks <= within, "{name}: {ticks} ticks > {within}");
    fault
}

#[test]
fn dead_pressure_transducer_faults_within_one_tick() {
    let f = check("dead transducer", Injection::DeadTransducer, "", 1);
    assert!(matches!(f, Fault::PressureRate { chamber: 0, .. }), "{f}");
}

/// With stiction and spool overlap (issue 6), a frozen link-2 piston-side
/// reading lets the force loop settle with the joint held by its seals, so
/// neither "valve open" nor "joint moved" holds: that took 6767 ticks (6.8 s)
/// to fault, when the joint broke away. The default transducer's noise
/// (10 kPa on 6.1 kPa counts, 1.6 counts RMS) makes a repeated reading
/// improbable, so 30 successive equal readings are stuck, still or not
/// (`stuck_identical_samples`): the fault comes at most 30 ticks after the
/// injection (28 measured: the count starts at the reading's last change).
#[test]
fn stuck_pressure_transducer_faults_within_the_stuck_time() {
    let f = check("stuck transducer", Injection::StuckTransducer, "", 31);
    assert!(matches!(f, Fault::PressureStuck { chamber: 0, .. }), "{f}");
}

#[test]
fn following_error_runaway_faults_within_one_tick() {
    let f = check(
        "following-error runaway",
        Injection::ReferenceJump,
        "[follower.safety]\nmax_following_error_deg = [20.0, 20.0, 20.0]\n",
        1,
    );
    assert!(matches!(f, Fault::FollowingError { joint: 1, .. }), "{f}");
    assert!(f.to_string().contains("following error"), "{f}");
}

#[test]
fn nan_encoder_faults_in_the_same_tick() {
    let f = check("NaN encoder", Injection::NanEncoder, "", 0);
    assert!(matches!(f, Fault::NonFiniteSensor { joint: 1 }), "{f}");
}

#[test]
fn non_finite_leader_input_faults_and_writes_the_safe_command() {
    // An operator torque of NaN would be refused by the range check; a NaN in
    // the controller's own arithmetic is what reaches the command check. A
    // torque limit of infinity lets a NaN through the clamp: it must fault.
    let cfg = SimConfig::default();
    let sc = scenario::find("link2-free").unwrap();
    let start = sc.trajectory.sample(0.0).0;
    let mut station = follower_station(&cfg, start, "<test>").unwrap();
    let mut arm = HydraulicArm::new(cfg.plant, None, start, 1);
    arm.set_amplifiers(true);
    let leader = LeaderState {
        position: start,
        velocity: Vector3::zeros(),
        operator_torque: Vector3::zeros(),
    };
    let ok = station.tick(&mut arm, &leader, cfg.period());
    assert!(ok.fault.is_none());
    // A leader velocity of +∞ is out of range: refused before the controller.
    let bad = LeaderState {
        velocity: Vector3::new(0.0, f64::INFINITY, 0.0),
        ..leader
    };
    let t = station.tick(&mut arm, &bad, cfg.period());
    println!("non-finite input: {}", t.fault.unwrap());
    assert_eq!(t.actuation, FollowerActuation::SAFE);
    assert!(t.fault.unwrap().to_string().contains("velocity"));
}

#[test]
fn nan_torque_faults_and_writes_the_safe_command() {
    // The controller of the default configuration, but a nominal gravity model
    // with a NaN in it: the torque command comes out NaN. It used to be
    // replaced by 0 (the arm dropped under gravity, no fault); it must fault.
    let cfg = SimConfig::default();
    let sc = scenario::find("link2-free").unwrap();
    let start = sc.trajectory.sample(0.0).0;
    let good = follower_station(&cfg, start, "<test>").unwrap();
    let mut nan_arm = cfg.plant.arm;
    nan_arm.link2_com = f64::NAN;
    let force_loops = [0, 1].map(|i| ForceLoop {
        nominal: cfg.plant.cylinders[i],
        bandwidth: cfg.follower.force_loop_bandwidth[i],
        overlap: cfg.follower.valve_overlap[i],
    });
    let mut station = FollowerStation::new(
        good.controller().clone(),
        nan_arm,
        force_loops,
        joint_limits(&cfg, 500.0),
        cfg.follower.safety.limits(),
    );
    let mut arm = HydraulicArm::new(cfg.plant, None, start, 1);
    arm.set_amplifiers(true);
    let leader = LeaderState {
        position: start,
        velocity: Vector3::zeros(),
        operator_torque: Vector3::zeros(),
    };
    let t = station.tick(&mut arm, &leader, cfg.period());
    let f = t.fault.expect("a NaN torque must fault");
    println!("NaN torque: safe state in the same tick: {f}");
    // The NaN reaches every joint whose nominal inertia or gravity uses
    // link 2's centre of mass (the base's inertia does): the first is named.
    assert!(matches!(f, Fault::NonFiniteCommand { .. }), "{f}");
    assert_eq!(t.actuation, FollowerActuation::SAFE);
    assert!(t.output.is_none());
}

/// The arm behind a driver that is descheduled now and then: every 200
/// ticks its frames stop for 25 ticks (the station reads the last frame
/// again), then one frame brings 26 periods of motion at once.
struct Bursty {
    arm: HydraulicArm,
    tick: u32,
    /// The last frame that came.
    held: Option<FollowerSensors>,
    /// Stamp the readings' intervals, as the `external` backend does from
    /// the driver's `driver_time_ns`; without, the tick's time is assumed.
    stamped: bool,
    dt: f64,
    /// From this tick on the link-2 piston-side transducer repeats its
    /// reading in every fresh frame (a stuck transducer), and the value held.
    stuck_from: Option<u32>,
    stuck: Option<f64>,
}

impl FollowerHardware for Bursty {
    fn read(&mut self) -> FollowerSensors {
        let phase = self.tick % 200;
        self.tick += 1;
        let stamp = |s: Option<f64>| if self.stamped { s } else { None };
        if let (true, Some(held)) = ((1..=25).contains(&phase), self.held) {
            return FollowerSensors {
                interval: stamp(Some(0.0)),
                ..held
            };
        }
        let gap = if phase == 26 { 26.0 } else { 1.0 };
        let mut fresh = FollowerSensors {
            interval: stamp(Some(gap * self.dt)),
            ..self.arm.read()
        };
        if self.stuck_from.is_some_and(|k| self.tick > k) {
            fresh.pressures[0][0] = *self.stuck.get_or_insert(fresh.pressures[0][0]);
        }
        self.held = Some(fresh);
        fresh
    }
    fn write(&mut self, command: &FollowerActuation) {
        self.arm.write(command);
    }
}

/// Link 2 follows a 0.6 rad/s (34°/s) sweep for 6 s behind a driver whose
/// frames stall for 25 ms every 200 ms (from tick `stuck_from` on with
/// link 2's piston-side transducer stuck); the first fault, if any.
fn bursty_driver(stamped: bool, stuck_from: Option<u32>) -> Option<(u32, Fault)> {
    let cfg = SimConfig::default();
    let sc = scenario::find("link2-free").unwrap();
    let start = sc.trajectory.sample(20.0).0;
    let mut station: FollowerStation = follower_station(&cfg, start, "<test>").unwrap();
    station.clear_fault();
    let dt = cfg.period();
    let mut hw = Bursty {
        arm: HydraulicArm::new(cfg.plant, None, start, 1),
        tick: 0,
        held: None,
        stamped,
        dt,
        stuck_from,
        stuck: None,
    };
    hw.arm.set_amplifiers(true);
    for k in 0..6000u32 {
        let t = f64::from(k) * dt;
        let leader = LeaderState {
            position: start + Vector3::new(0.0, 0.3 * (2.0 * t).sin(), 0.0),
            velocity: Vector3::new(0.0, 0.6 * (2.0 * t).cos(), 0.0),
            operator_torque: Vector3::zeros(),
        };
        let out = station.tick(&mut hw, &leader, dt);
        hw.arm.step(dt);
        if let Some(f) = out.fault {
            return Some((k, f));
        }
    }
    None
}

/// A driver's frame after a stall carries several periods of motion, and
/// the ticks of the stall read the previous frame again. Speeds and
/// pressure rates over the frames' own stamps see neither as a fault; over
/// the ticks' times (the baseline, and what the daemon did before: a CI run
/// on a loaded host powered down with "joint 2 velocity 384.5 deg/s") the
/// same motion faults, as overspeed, as a pressure rate past its limit (the
/// first one since link 2's force loop runs at 100 rad/s) or as a stuck
/// transducer.
#[test]
fn a_stalling_driver_is_judged_by_its_frames_stamps() {
    let baseline = bursty_driver(false, None);
    println!("tick times: {baseline:?}");
    assert!(
        matches!(
            baseline,
            Some((
                _,
                Fault::Overspeed { .. } | Fault::PressureStuck { .. } | Fault::PressureRate { .. }
            ))
        ),
        "the baseline must show the false fault: {baseline:?}"
    );
    let stamped = bursty_driver(true, None);
    println!("frame stamps: {stamped:?}");
    assert_eq!(stamped, None, "a fault on sound hardware");
}

/// The stamps do not hide a real fault: behind the same stalling driver, a
/// transducer that sticks at tick 2050 (in a stall-free stretch: the
/// stalls are at ticks 2001-2025 and 2201-2225) still faults, within the
/// stuck rule's 30 identical frames.
#[test]
fn a_stuck_transducer_behind_a_stalling_driver_still_faults() {
    let at = 2050;
    let got = bursty_driver(true, Some(at));
    println!("stuck from tick {at}, frame stamps: {got:?}");
    let Some((k, f)) = got else {
        panic!("a stuck transducer behind a stalling driver went unnoticed");
    };
    assert!(matches!(f, Fault::PressureStuck { .. }), "{f}");
    assert!(k > at && k <= at + 32, "faulted at tick {k}, stuck at {at}");
}
