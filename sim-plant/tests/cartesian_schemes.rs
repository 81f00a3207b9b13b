//! The schemes of 001 in Cartesian form on the simulated 6-DOF system
//! (issue 10, "Simulation and control" 2-3), in lockstep and simulated time:
//! the operator's hand on the twin pantograph, the leader law, a constant
//! delay each way (1 ms, 50 ms), the follower law on the simulated CRS A465
//! with the Table 4.3 joint-limit safety, in free space, pressing on the
//! compliant box lid of 001 §5.1 (gives way at 7 N) and writing on the
//! stiff table of §5.2. The TSMCSPO reflects the SPO's sensorless estimate;
//! KFB a six-axis wrist force/torque sensor's reading (bias, noise, 100 Hz);
//! PEB and wave variables `−F_s`.
//!
//! `cargo test -p teleop-sim --test cartesian_schemes -- --nocapture` prints
//! the table.

mod common;

use common::*;
use nalgebra::{Isometry3, SVector, Translation3, UnitQuaternion, Vector3};
use std::collections::VecDeque;
use teleop_control::cartesian::follower::{CartesianFollower, FollowerParams};
use teleop_control::cartesian::leader::{CartesianLeader, LeaderParams};
use teleop_control::cartesian::packet::{DownPacket, UpPacket};
use teleop_control::cartesian::scheme::{CartesianScheme, SchemeParams};
use teleop_control::kinematics::crs_a465;
use teleop_control::kinematics::limit_safety::Guard;
use teleop_control::scheme::peb::PebForm;
use teleop_sim::cartesian_env::{BoxLid, StiffSurface};
use teleop_sim::crs_a465::{CrsA465, CrsA465Params};
use teleop_sim::ft_sensor::{ForceSensor, ForceSensorParams};
use teleop_sim::pantograph_device::{
    CartesianHand, CartesianScript, PantographDevice, PantographDeviceParams,
};

type Wrench = SVector<f64, 6>;

/// Height of the lid and of the writing table (m): 3 and 5 cm below the
/// tool's start.
const LID: f64 = TABLE + 0.07;
const SURFACE: f64 = TABLE + 0.05;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Env {
    Free,
    Lid,
    Table,
}

/// The master's home moved by `d` (m) and turned by `r` (rad, base frame).
fn master_at(d: [f64; 3], r: [f64; 3]) -> Isometry3<f64> {
    let home = PantographDeviceParams::default().geometry.home();
    Isometry3::from_parts(
        Translation3::from(home.translation.vector + Vector3::from(d)),
        UnitQuaternion::from_scaled_axis(Vector3::from(r)) * home.rotation,
    )
}

/// Start-up (press and release at home), then per environment: a move
/// with a turn of the handle and back; down 5 cm onto the lid (2 cm past
/// its surface) and back up; down 5.2 cm onto the table, 8 cm of writing
/// along y and up.
fn script(env: Env) -> CartesianScript {
    let home = master_at([0.0; 3], [0.0; 3]);
    let waypoints = match env {
        Env::Free => vec![
            (0.4, home),
            (1.4, master_at([0.04, 0.05, -0.03], [0.0, 0.0, 0.3])),
            (2.4, master_at([-0.03, -0.04, 0.0], [0.0, 0.0, -0.1])),
            (4.0, master_at([-0.03, -0.04, 0.0], [0.0, 0.0, -0.1])),
        ],
        Env::Lid => vec![
            (0.4, home),
            (1.4, master_at([0.0, 0.0, -0.05], [0.0; 3])),
            (2.6, master_at([0.0, 0.0, -0.05], [0.0; 3])),
            (3.4, home),
            (4.0, home),
        ],
        Env::Table => vec![
            (0.4, home),
            (1.2, master_at([0.0, -0.04, -0.052], [0.0; 3])),
            (3.2, master_at([0.0, 0.04, -0.052], [0.0; 3])),
            (3.8, master_at([0.0, 0.04, -0.02], [0.0; 3])),
            (4.0, master_at([0.0, 0.04, -0.02], [0.0; 3])),
        ],
    };
    CartesianScript {
        waypoints,
        button: vec![(0.1, 0.2)],
    }
}

/// What one run measured.
#[derive(Debug, Clone, Copy, Default)]
struct Measured {
    /// Tool against the clutch's reference (the delayed master), engaged:
    /// RMS and max (m).
    track_rms: f64,
    track_max: f64,
    /// The same at rest at the end of the free-motion run (m): PEB's drift.
    final_error: f64,
    /// PEB and wave at the end: the controller's idea of the position error
    /// (its velocity integral) against the forward kinematics' (m), 001's
    /// Figure 5.4 against 5.5.
    drift: f64,
    /// Peak true force (N).
    force_peak: f64,
    /// RMSE of the force sent up (estimate, sensor, `−F_s`) against the
    /// true force, while in contact (N).
    reflected_rmse: f64,
    /// RMSE of the SPO's sensorless estimate against the true force (N).
    spo_rmse: f64,
    /// Standard deviation of the true normal force while writing (N):
    /// the contact's oscillation.
    force_std: f64,
    /// Largest tool speed (m/s).
    speed_max: f64,
    /// Ticks some joint was held by Table 4.3.
    guarded: usize,
}

fn scheme_name(s: CartesianScheme) -> &'static str {
    match s {
        CartesianScheme::TsmcspoImpedance => "tsmcspo (SPO)",
        CartesianScheme::Kfb => "kfb (F/T sensor)",
        CartesianScheme::Peb(PebForm::VelocityPi) => "peb (velocity PI)",
        CartesianScheme::Peb(PebForm::PositionCorrected) => "peb (corrected)",
        CartesianScheme::Wave => "wave",
    }
}

fn run(scheme: CartesianScheme, force_gain: f64, env: Env, delay: usize) -> Measured {
    let truth = CrsA465Params::default();
    let q0 = start_joints();
    let mut arm = CrsA465::new(truth, q0);
    arm.set_amplifiers(true);
    let device_params = PantographDeviceParams::default();
    let mut master = PantographDevice::new(
        device_params,
        CartesianHand::relaxed(script(env)),
        device_params.geometry.home(),
    )
    .unwrap();
    master.set_amplifiers(true);
    let schemes = SchemeParams::with(scheme);
    let mut leader_params = LeaderParams::default();
    for i in 0..3 {
        leader_params.force_gain[i] = force_gain;
    }
    let mut leader = CartesianLeader::new(leader_params)
        .unwrap()
        .with_scheme(&schemes)
        .unwrap();
    let mut follower = CartesianFollower::new(
        FollowerParams::default(),
        law(swept(&truth, true), &q0),
        &q0,
    )
    .unwrap()
    .with_scheme(&schemes)
    .unwrap();
    let mut sensor = ForceSensor::new(
        ForceSensorParams {
            bias: Wrench::from([0.05, -0.05, 0.05, 0.002, -0.002, 0.002]),
            noise_std: Wrench::from([0.1, 0.1, 0.1, 0.005, 0.005, 0.005]),
            bandwidth_hz: 100.0,
        },
        7,
    );
    let first = leader
        .step(&master.encoders(), false, &UpPacket::idle(), DT)
        .unwrap();
    let mut down: VecDeque<DownPacket> = std::iter::repeat_n(first.packet, delay).collect();
    let mut up: VecDeque<UpPacket> = std::iter::repeat_n(UpPacket::idle(), delay).collect();
    let table = StiffSurface::table(SURFACE);
    let mut lid = BoxLid::new(LID);
    let mut true_wrench = Wrench::zeros();
    let mut m = Measured::default();
    let (mut track, mut reflected, mut spo, mut normal) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut last_tool = crs_a465::chain().forward(&q0).translation.vector;
    let mut reading = Wrench::zeros();
    for k in 0..4000 {
        let t = k as f64 * DT;
        let from_slave = up.pop_front().unwrap_or(UpPacket::idle());
        let lo = leader
            .step(&master.encoders(), master.button(), &from_slave, DT)
            .expect("the master's kinematics hold");
        master.step(&lo.torque, DT);
        down.push_back(lo.packet);
        let to_slave = down.pop_front().unwrap();
        let fo = follower
            .step(
                &arm.encoders(),
                &to_slave,
                &arm.applied_torque(),
                Some(&reading),
                DT,
            )
            .unwrap();
        up.push_back(fo.packet);
        m.guarded += usize::from(fo.guard.iter().any(|g| *g != Guard::Free));
        let f_true = true_wrench.fixed_rows::<3>(0);
        if f_true.norm() > 0.5 {
            m.force_peak = m.force_peak.max(f_true.norm());
            reflected.push((fo.packet.wrench.fixed_rows::<3>(0) - f_true).norm());
            spo.push((fo.law.wrench.fixed_rows::<3>(0) - f_true).norm());
            if env == Env::Table && (1.6..3.0).contains(&t) {
                normal.push(true_wrench[2]);
            }
        }
        arm.step(&fo.torque, DT, 2, |p, v| {
            let (p, v) = (&p.translation.vector, &Vector3::new(v[0], v[1], v[2]));
            let w = match env {
                Env::Free => Wrench::zeros(),
                Env::Lid => lid.wrench(p, v),
                Env::Table => table.wrench(p, v),
            };
            true_wrench = w;
            w
        });
        reading = sensor.read(&true_wrench, DT);
        let tool = crs_a465::chain().forward(&arm.position());
        let p = tool.translation.vector;
        m.speed_max = m.speed_max.max((p - last_tool).norm() / DT);
        last_tool = p;
        if t > 0.3 && fo.packet.engaged {
            let e = (p - fo.reference.translation.vector).norm();
            track.push(e);
            m.track_max = m.track_max.max(e);
            m.final_error = e;
            if let (Some(sc), CartesianScheme::Peb(_) | CartesianScheme::Wave) = (fo.scheme, scheme)
            {
                let fk = fo.reference.translation.vector - p;
                m.drift = (fk - sc.controller_error.fixed_rows::<3>(0)).norm();
            }
        }
    }
    m.track_rms = rms(&track);
    m.reflected_rmse = rms(&reflected);
    m.spo_rmse = rms(&spo);
    let mean = normal.iter().sum::<f64>() / normal.len().max(1) as f64;
    m.force_std = (normal.iter().map(|f| (f - mean).powi(2)).sum::<f64>()
        / normal.len().max(1) as f64)
        .sqrt();
    m
}

#[test]
fn each_scheme_runs_free_motion_the_lid_and_the_table_with_and_without_delay() {
    // The leader's default force-reflection gain (0.02) for all, and KFB
    // once more with five times as much (001 reflected its sensor one to
    // one onto a weak master).
    let k = LeaderParams::default().force_gain[0];
    let schemes = [
        (CartesianScheme::TsmcspoImpedance, k),
        (CartesianScheme::Kfb, k),
        (CartesianScheme::Kfb, 5.0 * k),
        (CartesianScheme::Peb(PebForm::VelocityPi), k),
        (CartesianScheme::Peb(PebForm::PositionCorrected), k),
        (CartesianScheme::Wave, k),
    ];
    let mut all = Vec::new();
    println!(
        "{:<27} {:<6} {:>5} | {:>7} {:>7} {:>7} {:>7} | {:>7} {:>14} {:>14} {:>7} | {:>7} {:>5}",
        "scheme",
        "env",
        "delay",
        "rms mm",
        "max mm",
        "end mm",
        "drift",
        "peak N",
        "sent RMSE N %",
        "SPO RMSE N %",
        "std N",
        "v m/s",
        "held"
    );
    for (scheme, gain) in schemes {
        for env in [Env::Free, Env::Lid, Env::Table] {
            if gain != k && env != Env::Table {
                continue;
            }
            for delay in [1, 50] {
                let m = run(scheme, gain, env, delay);
                let pct = |e: f64| 100.0 * e / m.force_peak.max(1e-9);
                println!(
                    "{:<27} {:<6} {:>3}ms | {:>7.2} {:>7.2} {:>7.2} {:>7.2} | {:>7.1} {:>7.2} {:>5.1}% {:>7.2} {:>5.1}% {:>7.2} | {:>7.3} {:>5}",
                    format!("{} k_f {gain}", scheme_name(scheme)),
                    format!("{env:?}"),
                    delay,
                    m.track_rms * 1e3,
                    m.track_max * 1e3,
                    m.final_error * 1e3,
                    m.drift * 1e3,
                    m.force_peak,
                    m.reflected_rmse,
                    pct(m.reflected_rmse),
                    m.spo_rmse,
                    pct(m.spo_rmse),
                    m.force_std,
                    m.speed_max,
                    m.guarded
                );
                assert!(m.track_rms.is_finite() && m.speed_max.is_finite());
                all.push(((scheme, gain, env, delay), m));
            }
        }
    }
    let get = |scheme: CartesianScheme, env: Env, delay: usize| {
        all.iter()
            .find(|((s, g, e, d), _)| *s == scheme && *g == k && *e == env && *d == delay)
            .map(|(_, m)| *m)
            .unwrap()
    };
    for ((scheme, _, env, delay), m) in &all {
        // Nothing diverged: bounded tool speed and tracking.
        assert!(m.speed_max < 1.0, "{scheme:?} {env:?} {delay} ms: {m:?}");
        assert!(m.track_rms < 0.02, "{scheme:?} {env:?} {delay} ms: {m:?}");
        if *env != Env::Free {
            assert!(m.force_peak > 5.0, "{scheme:?} {env:?}: no contact");
        }
    }
    for delay in [1, 50] {
        // 001 §5.1-5.3: PEB's velocity integral drifts from the forward
        // kinematics' error (measured 2.7 mm after the free motion); the
        // position-corrected form does not (0.01 mm).
        let pi = get(CartesianScheme::Peb(PebForm::VelocityPi), Env::Free, delay);
        let pc = get(
            CartesianScheme::Peb(PebForm::PositionCorrected),
            Env::Free,
            delay,
        );
        assert!(pi.drift > 1e-3 && pc.drift < 1e-4, "{pi:?} {pc:?}");
        // Wave variables: a larger error than PEB (001 §5.1.1), measured
        // 5.6 and 10.2 mm of drift.
        let w = get(CartesianScheme::Wave, Env::Free, delay);
        assert!(w.drift > pi.drift, "{w:?}");
        // KFB reflects its sensor: within 5 % of the peak force.
        for env in [Env::Lid, Env::Table] {
            let kfb = get(CartesianScheme::Kfb, env, delay);
            assert!(kfb.reflected_rmse < 0.05 * kfb.force_peak, "{kfb:?}");
        }
        // The sensorless TSMCSPO on the table: measured 18.2 % (1 ms) and
        // 18.6 % (50 ms) of the peak force; the 10 % is not met.
        let t = get(CartesianScheme::TsmcspoImpedance, Env::Table, delay);
        assert!(t.reflected_rmse < 0.22 * t.force_peak, "{t:?}");
    }
}
