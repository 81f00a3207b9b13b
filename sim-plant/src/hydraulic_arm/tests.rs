//! Each plant effect in isolation, against a hand case.

use super::*;
use crate::friction::Stiction;
use crate::valve::ValveParams;

/// The datasheet arm with the effect under test switched on by `f`.
fn arm_with(f: impl FnOnce(&mut HydraulicArmParams), start: Vector3<f64>) -> HydraulicArm {
    let mut p = HydraulicArmParams::datasheet();
    f(&mut p);
    let mut arm = HydraulicArm::new(p, None, start, 1);
    arm.set_amplifiers(true);
    arm
}

fn run(arm: &mut HydraulicArm, cmd: FollowerActuation, ticks: usize) {
    arm.write(&cmd);
    for _ in 0..ticks {
        arm.step(1e-3);
    }
}

#[test]
fn unpowered_arm_holds_with_centred_valves() {
    let start = Vector3::new(0.0, 0.5, 0.3);
    let mut arm = HydraulicArm::new(HydraulicArmParams::default(), None, start, 1);
    for _ in 0..2000 {
        arm.step(1e-3);
    }
    let q = arm.position();
    // Centred (overlapped) valves trap the oil: the pitch joints sag only by
    // compliance and leakage (well under a degree in 2 s).
    assert!((q - start).abs().max() < 0.5f64.to_radians(), "{q:?}");
    assert!(q.iter().all(|v| v.is_finite()));
}

#[test]
fn open_valve_extends_the_cylinder_and_raises_the_joint() {
    let start = Vector3::new(0.0, 0.5, 0.3);
    let mut arm = HydraulicArm::new(HydraulicArmParams::default(), None, start, 1);
    arm.set_amplifiers(true);
    let cmd = FollowerActuation {
        base_torque: 0.0,
        spool: [0.3, 0.0],
    };
    run(&mut arm, cmd, 300);
    assert!(arm.position()[1] > start[1] + 0.05);
}

/// Hand case: a command inside the spool overlap meters no flow, so the
/// piston stays where the trapped oil holds it; the same command on a
/// zero-lap valve moves the joint.
#[test]
fn deadband_holds_the_piston_below_its_threshold() {
    let start = Vector3::new(0.0, 0.5, 0.3);
    let cmd = FollowerActuation {
        base_torque: 0.0,
        spool: [0.015, 0.0],
    };
    let lapped = ValveParams {
        deadband: 0.02,
        ..ValveParams::IDEAL
    };
    let mut held = arm_with(|p| p.valves = [lapped; 2], start);
    let mut moved = arm_with(|_| {}, start);
    run(&mut held, cmd, 1000);
    run(&mut moved, cmd, 1000);
    assert!(
        (held.spools()[0] - 0.015).abs() < 1e-6,
        "the spool itself moves"
    );
    let still = (held.position()[1] - start[1]).abs();
    let went = moved.position()[1] - start[1];
    assert!(
        still < 0.05f64.to_radians(),
        "lapped valve moved {still} rad"
    );
    assert!(
        went > 20.0 * still.max(1e-4),
        "zero-lap valve moved only {went} rad"
    );
}

/// Hand case: the base is held by static friction of 12 N·m. A motor torque
/// of 10 N·m leaves it exactly where it is; 14 N·m breaks it away.
#[test]
fn stiction_holds_a_joint_against_a_torque_below_break_away() {
    let start = Vector3::new(0.2, 0.5, 0.3);
    let sticky = |p: &mut HydraulicArmParams| {
        p.base.stiction = Stiction {
            static_friction: 12.0,
            stribeck_velocity: 0.02,
        };
    };
    let torque = |t| FollowerActuation {
        base_torque: t,
        spool: [0.0; 2],
    };
    let mut arm = arm_with(sticky, start);
    run(&mut arm, torque(10.0), 2000);
    assert_eq!(arm.position()[0], start[0]);
    assert_eq!(arm.friction_modes()[0], FrictionMode::Stuck);
    let mut arm = arm_with(sticky, start);
    run(&mut arm, torque(14.0), 2000);
    assert!(arm.position()[0] > start[0] + 0.01);
    // the ideal datasheet bearing (break-away = Coulomb = 8 N·m) moves at 10 N·m
    let mut arm = arm_with(|_| {}, start);
    run(&mut arm, torque(10.0), 2000);
    assert!(arm.position()[0] > start[0] + 0.01);
}

/// A joint that slides to a stop sticks there instead of chattering around
/// zero velocity: once it has stopped the angle is constant to the bit.
#[test]
fn a_sliding_joint_sticks_when_it_stops() {
    let start = Vector3::new(0.0, 0.5, 0.3);
    let mut arm = arm_with(|p| p.base.stiction.static_friction = 12.0, start);
    let push = FollowerActuation {
        base_torque: 40.0,
        spool: [0.0; 2],
    };
    run(&mut arm, push, 300);
    assert!(arm.velocity()[0] > 0.1);
    run(&mut arm, FollowerActuation::SAFE, 3000);
    let stopped = arm.position()[0];
    run(&mut arm, FollowerActuation::SAFE, 500);
    assert_eq!(arm.position()[0], stopped);
    assert_eq!(arm.velocity()[0], 0.0);
}

/// The transducers report what a 12-bit ADC over 25 MPa can: multiples of
/// one count, behind the true pressure by their lag after a step.
#[test]
fn pressure_readings_are_quantised_and_lag() {
    let start = Vector3::new(0.0, 0.5, 0.3);
    let mut arm = arm_with(
        |p| {
            p.pressure_sensor = crate::sensors::PressureSensorParams {
                noise_std: 0.0,
                ..Default::default()
            }
        },
        start,
    );
    let res = 25.0e6 / 4095.0;
    let cmd = FollowerActuation {
        base_torque: 0.0,
        spool: [0.5, 0.0],
    };
    run(&mut arm, cmd, 2);
    let read = arm.read().pressures[0][0];
    assert!(((read / res) - (read / res).round()).abs() < 1e-9);
    // the chamber pressure jumped within 2 ms; the 1 ms lag has not caught up
    let truth = arm.state[P];
    assert!((read - truth).abs() > 5.0 * res, "{read} vs {truth}");
}

#[test]
fn payload_is_held_between_its_times_and_loads_the_arm() {
    let start = Vector3::new(0.0, 0.5, 0.3);
    let payload = Payload {
        mass: 10.0,
        pick_up: 0.5,
        put_down: 1.0,
    };
    let mut arm =
        HydraulicArm::new(HydraulicArmParams::datasheet(), None, start, 1).with_payload(payload);
    let mut bare = HydraulicArm::new(HydraulicArmParams::datasheet(), None, start, 1);
    for _ in 0..800 {
        arm.step(1e-3);
        bare.step(1e-3);
    }
    assert!(arm.holds_payload());
    // 10 kg more at the tool: the trapped oil compresses further
    assert!(arm.position()[1] < bare.position()[1] - 1e-5);
    for _ in 0..300 {
        arm.step(1e-3);
    }
    assert!(!arm.holds_payload());
}
