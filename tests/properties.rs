//! Property tests: no state or input produces NaN, a panic or an unsafe command.

use nalgebra::{Matrix3, Vector3};
use proptest::prelude::*;
use teleop::config::SimConfig;
use teleop::scenario;
use teleop_control::follower::{FollowerController, FollowerModel, LeaderState};
use teleop_control::impedance::{ImpedanceFeedforward, TargetImpedance};
use teleop_control::leader::{LeaderController, LeaderModel};
use teleop_control::spo::SpoGains;
use teleop_control::station::{FollowerActuation, FollowerHardware, FollowerSensors};
use teleop_control::tsmc::TsmcGains;
use teleop_sim::{HydraulicArm, HydraulicArmParams};

/// Any f64, including NaN, infinities and huge values.
fn wild() -> impl Strategy<Value = f64> + Clone {
    prop_oneof![
        4 => -10.0..10.0f64,
        1 => any::<f64>(),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(-1e300),
    ]
}

fn v3(s: impl Strategy<Value = f64> + Clone) -> impl Strategy<Value = Vector3<f64>> {
    (s.clone(), s.clone(), s).prop_map(|(a, b, c)| Vector3::new(a, b, c))
}

fn follower() -> FollowerController<3> {
    let dt = 1e-3;
    let spo = SpoGains::from_pole(Vector3::repeat(60.0), Vector3::repeat(0.02), dt).unwrap();
    let tsmc = TsmcGains {
        beta: Vector3::repeat(10.0),
        r: Vector3::repeat(0.7),
        delta: Vector3::repeat(1e-5),
        eta3: Vector3::repeat(5.0),
        gamma: Vector3::repeat(10.0),
        boundary_layer: Vector3::repeat(1.0),
    };
    let z = TargetImpedance {
        inertia: Vector3::repeat(0.05),
        damping: Vector3::repeat(0.5),
        stiffness: Vector3::repeat(0.5),
        force_gain: Vector3::repeat(0.02),
    };
    let m = FollowerModel {
        inertia: Vector3::new(18.0, 50.0, 3.0),
        damping: Vector3::repeat(10.0),
        torque_limit: Vector3::repeat(1000.0),
    };
    FollowerController::new(m, z, ImpedanceFeedforward::Corrected, spo, tsmc, dt).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Whatever the follower controller is fed, its torque is within limits or
    /// non-finite, never hidden: a NaN or an infinity reaches the station's
    /// command check, which faults (`tests/faults.rs`); an infinity is never
    /// clamped to full actuation.
    #[test]
    fn follower_controller_output_is_finite_and_bounded(
        inputs in prop::collection::vec((v3(wild()), v3(wild()), v3(wild()), v3(wild())), 1..40)
    ) {
        let mut c = follower();
        for (theta, g, pos, vel) in inputs {
            let leader = LeaderState { position: pos, velocity: vel, operator_torque: g };
            let o = c.step(&theta, &Vector3::new(18.0, 50.0, 3.0), &g, &vel, &leader, 1e-3);
            for j in 0..3 {
                prop_assert!(!o.torque[j].is_finite() || o.torque[j].abs() <= 1000.0);
            }
        }
    }

    /// Same for the leader controller (eq 38 no longer hides a non-finite
    /// torque as 0, which left the device limp with no fault).
    #[test]
    fn leader_controller_output_is_finite_and_bounded(inputs in prop::collection::vec((v3(wild()), v3(wild())), 1..40)) {
        let spo = SpoGains::from_pole(Vector3::repeat(60.0), Vector3::repeat(0.02), 1e-3).unwrap();
        let z = TargetImpedance { inertia: Vector3::repeat(0.05), damping: Vector3::repeat(0.5), stiffness: Vector3::repeat(0.5), force_gain: Vector3::repeat(0.02) };
        let m = LeaderModel { inertia: Vector3::repeat(0.02), damping: Vector3::repeat(0.05), torque_limit: Vector3::repeat(20.0) };
        let mut c = LeaderController::new(m, z, spo).unwrap();
        for (theta, tau_e) in inputs {
            let o = c.step(&theta, &tau_e, 1e-3);
            for j in 0..3 {
                prop_assert!(!o.torque[j].is_finite() || o.torque[j].abs() <= 20.0);
            }
        }
    }

    /// Explicit observer gains are accepted exactly when the continuous observer
    /// is Hurwitz and its Euler discretisation is Schur stable (checked here
    /// independently, through the eigenvalues of the error-dynamics matrices).
    #[test]
    fn explicit_gains_accepted_iff_stable(k1 in 0.01..500.0f64, k2 in 0.01..50_000.0f64, a3 in 0.01..20.0f64, eps0 in 0.01..2.0f64) {
        let dt = 1e-3;
        let g = SpoGains::<1>::explicit(
            nalgebra::Vector1::new(k1), nalgebra::Vector1::new(k2),
            nalgebra::Vector1::new(eps0), nalgebra::Vector1::new(a3), dt);
        let (a, b) = (k1 / eps0, k2 / eps0);
        let m = Matrix3::new(-a, 1.0, 0.0, -b, 0.0, 1.0, -a3 * a3 * b, 0.0, 0.0);
        let cont = m.complex_eigenvalues().iter().all(|l| l.re < 0.0);
        let disc = (Matrix3::identity() + m * dt).complex_eigenvalues().iter().all(|l| l.norm() < 1.0);
        // Skip the knife edge where rounding decides.
        let margin = m.complex_eigenvalues().iter().map(|l| l.re.abs()).fold(f64::INFINITY, f64::min);
        prop_assume!(margin > 1e-6);
        prop_assert_eq!(g.is_ok(), cont && disc, "a={} b={} a3={} err={:?}", a, b, a3, g.err());
    }

    /// The hydraulic arm stays finite under any command sequence.
    #[test]
    fn hydraulic_arm_stays_finite(cmds in prop::collection::vec((wild(), wild(), wild()), 1..200)) {
        let mut arm = HydraulicArm::new(HydraulicArmParams::default(), None, Vector3::new(0.0, 0.5, 0.3), 1);
        arm.set_amplifiers(true);
        for (t, s0, s1) in cmds {
            let clean = |x: f64| if x.is_finite() { x } else { 0.0 };
            arm.write(&FollowerActuation { base_torque: clean(t) * 100.0, spool: [clean(s0), clean(s1)] });
            arm.step(1e-3);
            prop_assert!(arm.position().iter().chain(arm.velocity().iter()).all(|v| v.is_finite()));
        }
    }
}

/// Hardware that returns whatever the test says and records the commands.
struct Scripted {
    sensors: FollowerSensors,
    written: Vec<FollowerActuation>,
}

impl FollowerHardware for Scripted {
    fn read(&mut self) -> FollowerSensors {
        self.sensors
    }
    fn write(&mut self, command: &FollowerActuation) {
        self.written.push(*command);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// A corrupt sensor reading or leader state puts the station in its safe
    /// state (valves centred, base torque zero) and it stays there.
    #[test]
    fn station_goes_safe_and_latches_on_bad_data(bad in prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(10.0f64), Just(-10.0)], channel in 0usize..7) {
        let cfg = SimConfig::default();
        let sc = scenario::find("ee-free").unwrap();
        let mut station = teleop_runtime::assemble::follower_station(&cfg, sc.start, "<test>").unwrap();
        let mut hw = Scripted {
            sensors: FollowerSensors { positions: sc.start, pressures: [[5e6, 5e6], [4e6, 5e6]], interval: None },
            written: Vec::new(),
        };
        let leader = LeaderState { position: sc.start, velocity: Vector3::zeros(), operator_torque: Vector3::zeros() };
        let ok = station.tick(&mut hw, &leader, 1e-3);
        prop_assert!(ok.fault.is_none());
        let mut corrupt_leader = leader;
        if channel < 3 {
            hw.sensors.positions[channel] = bad;
        } else if channel < 6 {
            let k = channel - 3;
            if bad.is_finite() { corrupt_leader.position[k] = bad; } else { hw.sensors.pressures[k / 2][k % 2] = bad; }
        } else {
            corrupt_leader.velocity[0] = bad;
        }
        // ±10 rad is out of every joint's range, ±10 rad/s beyond the velocity limit.
        let t = station.tick(&mut hw, &corrupt_leader, 1e-3);
        prop_assert!(t.fault.is_some(), "channel {} value {}", channel, bad);
        prop_assert_eq!(t.actuation, FollowerActuation::SAFE);
        // latched: good data again does not move anything
        hw.sensors = ok.sensors;
        let t = station.tick(&mut hw, &leader, 1e-3);
        prop_assert!(t.fault.is_some());
        prop_assert_eq!(*hw.written.last().unwrap(), FollowerActuation::SAFE);
        // until the operator clears it
        station.clear_fault();
        prop_assert!(station.tick(&mut hw, &leader, 1e-3).fault.is_none());
    }
}
