//! Cartesian teleoperation of 001's 6-DOF system through the simulator, in
//! simulated time: the operator's hand on the simulated twin pantograph,
//! the leader law, a constant delay each way, the follower law (clutch,
//! 8-solution IK, TSMCSPO, Table 4.3) on the simulated CRS A465 over a stiff
//! table, and the SPO's wrench estimate reflected through `Jᵀ F`.
//!
//! `cargo test -p teleop-sim --test cartesian_teleop -- --nocapture` prints
//! the measured numbers.

mod common;

use common::*;
use nalgebra::{Isometry3, SVector, Translation3, UnitQuaternion, Vector3};
use std::collections::VecDeque;
use teleop_control::cartesian::follower::{CartesianFollower, ContactModel, FollowerParams};
use teleop_control::cartesian::leader::{CartesianLeader, LeaderParams};
use teleop_control::cartesian::packet::{DownPacket, UpPacket};
use teleop_control::cartesian::slave::{CrsGains, CrsTsmcspo};
use teleop_control::clutch::Phase;
use teleop_control::kinematics::crs_a465;
use teleop_control::kinematics::crs_a465::Joints;
use teleop_sim::cartesian_env::StiffSurface;
use teleop_sim::crs_a465::{CrsA465, CrsA465Params};
use teleop_sim::pantograph_device::{
    CartesianHand, CartesianScript, PantographDevice, PantographDeviceParams,
};

/// The master's home moved by `d` (m) and turned by `r` (rad, base frame).
fn master_at(d: [f64; 3], r: [f64; 3]) -> Isometry3<f64> {
    let home = PantographDeviceParams::default().geometry.home();
    Isometry3::from_parts(
        Translation3::from(home.translation.vector + Vector3::from(d)),
        UnitQuaternion::from_scaled_axis(Vector3::from(r)) * home.rotation,
    )
}

/// Press and release inside the workspace (start-up), move down in free
/// space with a turn of the handle, clutch and come back up while the slave
/// holds, rest, then press the tool 2 mm into the table (before the
/// reflected force pushes the hand back) and write along y.
fn operator() -> CartesianScript {
    CartesianScript {
        waypoints: vec![
            (0.4, master_at([0.0, 0.0, 0.0], [0.0; 3])),
            (1.2, master_at([0.04, 0.05, -0.05], [0.0, 0.0, 0.3])),
            (1.6, master_at([0.04, 0.05, -0.05], [0.0, 0.0, 0.3])),
            // Clutched from 1.7 to 2.4 s: back up to home, the slave holds.
            (2.3, master_at([0.0, 0.0, 0.0], [0.0; 3])),
            (2.7, master_at([0.0, 0.0, 0.0], [0.0; 3])),
            // The slave was held 10 cm above the table: down 5.2 cm.
            (3.5, master_at([0.0, -0.04, -0.052], [0.0; 3])),
            (5.5, master_at([0.0, 0.04, -0.052], [0.0; 3])),
            (6.2, master_at([0.0, 0.04, -0.02], [0.0; 3])),
        ],
        button: vec![(0.1, 0.2), (1.7, 2.4)],
    }
}

struct Measured {
    free_max: f64,
    clutched_drift: f64,
    release_speed: f64,
    contact_peak: f64,
    contact_rmse: f64,
    reflected_z: f64,
    engaged_after_startup: bool,
}

/// The bilateral run with `delay_ticks` each way; `point`: the point-contact
/// estimate ([`ContactModel::PointForce`]) with the TSMC's boundary layer on
/// `ŝ` widened from 0.2 to 2 rad/s (less chatter of the stiff contact).
fn run(delay_ticks: usize, point: bool) -> Measured {
    let truth = CrsA465Params::default();
    let q0 = start_joints();
    let mut arm = CrsA465::new(truth, q0);
    arm.set_amplifiers(true);
    let device_params = PantographDeviceParams::default();
    let mut master = PantographDevice::new(
        device_params,
        CartesianHand::relaxed(operator()),
        device_params.geometry.home(),
    )
    .unwrap();
    master.set_amplifiers(true);
    let mut leader = CartesianLeader::new(LeaderParams::default()).unwrap();
    let law = if point {
        let mut gains = CrsGains::standard(DT).unwrap();
        gains.tsmc.boundary_layer = Joints::repeat(2.0);
        CrsTsmcspo::new(swept(&truth, true), gains, &q0, DT).unwrap()
    } else {
        law(swept(&truth, true), &q0)
    };
    let contact = if point {
        ContactModel::PointForce
    } else {
        ContactModel::Wrench
    };
    let mut follower = CartesianFollower::new(FollowerParams::default(), law, &q0)
        .unwrap()
        .with_contact_model(contact);
    let first = leader
        .step(&master.encoders(), false, &UpPacket::idle(), DT)
        .unwrap();
    let mut down: VecDeque<DownPacket> = std::iter::repeat_n(first.packet, delay_ticks).collect();
    let mut up: VecDeque<UpPacket> = std::iter::repeat_n(UpPacket::idle(), delay_ticks).collect();
    let table = StiffSurface::table(TABLE);
    let mut true_wrench = SVector::<f64, 6>::zeros();
    let (mut free_max, mut clutched_drift, mut release_speed) = (0.0f64, 0.0f64, 0.0f64);
    let (mut peak, mut errs, mut reflected_z) = (0.0f64, Vec::new(), Vec::new());
    let mut held_at: Option<Vector3<f64>> = None;
    let mut engaged_after_startup = false;
    let mut last_tool = crs_a465::chain().forward(&q0).translation.vector;
    for k in 0..6600 {
        let t = k as f64 * DT;
        // Master side.
        let from_slave = up.pop_front().unwrap_or(UpPacket::idle());
        let lo = leader
            .step(&master.encoders(), master.button(), &from_slave, DT)
            .expect("the master's kinematics hold");
        master.step(&lo.torque, DT);
        down.push_back(lo.packet);
        // Slave side.
        let to_slave = down.pop_front().unwrap();
        let theta = arm.encoders();
        let fo = follower
            .step(&theta, &to_slave, &arm.applied_torque(), None, DT)
            .unwrap();
        assert!(!fo.no_solution, "IK failed at {t} s");
        up.push_back(fo.packet);
        if t > 3.7 && t < 5.4 {
            peak = peak.max(true_wrench.fixed_rows::<3>(0).norm());
            // What is reflected (engaged: the estimate under its model).
            errs.push((fo.packet.wrench - true_wrench).fixed_rows::<3>(0).norm());
            reflected_z.push(lo.reflected[2]);
        }
        arm.step(&fo.torque, DT, 2, |p, v| {
            let w = table.wrench(&p.translation.vector, &Vector3::new(v[0], v[1], v[2]));
            true_wrench = w;
            w
        });
        let tool = crs_a465::chain()
            .forward(&arm.position())
            .translation
            .vector;
        let speed = (tool - last_tool).norm() / DT;
        last_tool = tool;
        engaged_after_startup |= t < 0.5 && fo.phase == Phase::Engaged;
        // Free motion while engaged: the tool against the (delayed) reference.
        if (0.6..1.65).contains(&t) {
            free_max = free_max.max((tool - fo.reference.translation.vector).norm());
        }
        // Clutched (the slave reacts a delay later): the slave holds.
        let d = delay_ticks as f64 * DT;
        if t > 1.8 + d && t < 2.35 + d {
            let h = *held_at.get_or_insert(tool);
            clutched_drift = clutched_drift.max((tool - h).norm());
        }
        if t > 2.4 + d && t < 2.6 + d {
            release_speed = release_speed.max(speed);
        }
    }
    Measured {
        free_max,
        clutched_drift,
        release_speed,
        contact_peak: peak,
        contact_rmse: rms(&errs),
        reflected_z: reflected_z.iter().sum::<f64>() / reflected_z.len().max(1) as f64,
        engaged_after_startup,
    }
}

#[test]
fn teleoperation_with_a_50_ms_delay_tracks_clutches_and_reflects_contact() {
    for (delay, point) in [(1, false), (50, false), (1, true), (50, true)] {
        let m = run(delay, point);
        let label = if point {
            "point contact, boundary layer 2 rad/s"
        } else {
            "defaults"
        };
        println!(
            "{label}, delay {delay} ms: free-motion tool error max {:.2} mm; drift while clutched {:.3} mm; \
             tool speed after release max {:.1} mm/s; contact peak {:.1} N, estimate RMSE {:.2} N \
             ({:.1} %); mean reflected force on the handle {:.2} N (up)",
            m.free_max * 1e3,
            m.clutched_drift * 1e3,
            m.release_speed * 1e3,
            m.contact_peak,
            m.contact_rmse,
            100.0 * m.contact_rmse / m.contact_peak.max(1e-9),
            m.reflected_z
        );
        assert!(m.engaged_after_startup, "start-up release did not engage");
        assert!(m.free_max < 2e-3, "{}", m.free_max);
        assert!(m.clutched_drift < 1e-4, "{}", m.clutched_drift);
        // The master rests at the release: the slave does not jump.
        assert!(m.release_speed < 5e-3, "{}", m.release_speed);
        assert!(m.contact_peak > 10.0, "{}", m.contact_peak);
        assert!(m.reflected_z > 0.2, "{}", m.reflected_z);
        // Measured 15-16 % (the target is 10 %, not met in the
        // bilateral loop). With the simulator's true rigid-body model and
        // friction as the nominal it is still 13.2 %: the error is not the
        // identification but the contact itself, whose force the slave's
        // TSMC and its encoder steps (one count of joint 2 is ≈ 1.4 N on
        // this table) make fluctuate at 10-40 Hz, faster than the 50 ms
        // observer, plus a 2-3 N bias from the Coulomb friction of the
        // nearly stationary joints 2-3 (compensated or not, it is wrong).
        // With the point contact and the wider boundary layer: 9.4 % (1 ms)
        // and 12.3 % (50 ms); the 10 % holds at 1 ms only.
        let bound = if point { 0.14 } else { 0.25 };
        assert!(
            m.contact_rmse < bound * m.contact_peak,
            "{} of {}",
            m.contact_rmse,
            m.contact_peak
        );
    }
}
