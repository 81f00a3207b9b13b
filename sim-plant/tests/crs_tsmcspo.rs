//! Per-joint TSMCSPO on the simulated CRS A465 (issue 10, both seeds
//! joined), in simulated time: a Cartesian path through the 8-solution
//! inverse kinematics, free motion then "writing" on the stiff table, and the
//! SPO's wrench estimate `−J^{−T} τ̂_e` against the true contact force.
//!
//! `cargo test -p teleop-sim --test crs_tsmcspo -- --nocapture` prints the
//! measured numbers.

mod common;

use common::*;
use nalgebra::{SVector, Vector3};
use teleop_control::cartesian::slave::{CrsNominal, IkTracker, JointReference};
use teleop_control::kinematics::crs_a465::{self, Joints};
use teleop_control::kinematics::dls::Damping;
use teleop_control::kinematics::multirate::{CrsJacobian, Rates, SlowHold};
use teleop_sim::cartesian_env::StiffSurface;
use teleop_sim::crs_a465::{CrsA465, CrsA465Params};
use teleop_sim::crs_identify;
use teleop_sim::pantograph_device::CartesianScript;

/// What one run measured.
struct Run {
    /// Tool position error in free motion (m): max and RMS.
    free_max: f64,
    free_rms: f64,
    /// Over the contact phase: RMSE of the force estimate (N) and the peak
    /// true force (N).
    force_rmse: f64,
    force_peak: f64,
    /// The same for the normal component alone.
    normal_rmse: f64,
    /// IK ticks without a feasible solution.
    no_solution: usize,
}

/// Free motion (1.5 s), down onto the table to `depth` below its surface,
/// 12 cm of writing along y in 2 s, and up again.
fn script(depth: f64) -> CartesianScript {
    let z_free = TABLE + 0.10;
    let z_in = TABLE - depth;
    CartesianScript {
        waypoints: vec![
            (0.3, down_at(0.45, 0.0, z_free)),
            (1.0, down_at(0.40, 0.08, z_free + 0.05)),
            (1.8, down_at(0.45, -0.06, z_free)),
            (2.6, down_at(0.45, -0.06, z_in)),
            (4.6, down_at(0.45, 0.06, z_in)),
            (5.2, down_at(0.45, 0.06, z_free)),
        ],
        button: Vec::new(),
    }
}

fn run(depth: f64, nominal: CrsNominal) -> Run {
    let truth = CrsA465Params::default();
    let q0 = start_joints();
    let mut arm = CrsA465::new(truth, q0);
    arm.set_amplifiers(true);
    let mut law = law(nominal, &q0);
    let mut ik = IkTracker::new(q0);
    let damping = Damping {
        threshold: 0.02,
        max: 0.05,
    };
    let mut slow = SlowHold::<CrsJacobian>::new(&Rates::default()).unwrap();
    let table = StiffSurface::table(TABLE);
    let path = script(depth);
    let (mut free, mut force_err, mut normal_err) = (Vec::new(), Vec::new(), Vec::new());
    let (mut peak, mut no_solution) = (0.0f64, 0usize);
    let mut true_wrench = SVector::<f64, 6>::zeros();
    for k in 0..5600 {
        let t = k as f64 * DT;
        let theta = arm.encoders();
        let jac = *slow.tick(|| CrsJacobian::at(&theta, &damping));
        let (pose, twist) = path.sample(t);
        let position = ik.solve(&pose).unwrap_or_else(|| {
            no_solution += 1;
            ik.previous()
        });
        let reference = JointReference {
            position,
            velocity: jac.joint_rates(&twist),
        };
        let out = law.step(&theta, &reference, &arm.applied_torque(), &jac, DT);
        // The estimate of this tick belongs to the state the encoders read.
        if t > 2.9 && t < 4.5 {
            let e = out.wrench.fixed_rows::<3>(0) - true_wrench.fixed_rows::<3>(0);
            force_err.push(e.norm());
            normal_err.push(out.wrench[2] - true_wrench[2]);
            peak = peak.max(true_wrench.fixed_rows::<3>(0).norm());
        }
        arm.step(&out.torque, DT, 2, |p, v| {
            let w = table.wrench(&p.translation.vector, &Vector3::new(v[0], v[1], v[2]));
            true_wrench = w;
            w
        });
        if t < 1.9 {
            let tool = crs_a465::chain().forward(&arm.position());
            free.push((tool.translation.vector - pose.translation.vector).norm());
        }
    }
    Run {
        free_max: free.iter().copied().fold(0.0, f64::max),
        free_rms: rms(&free),
        force_rmse: rms(&force_err),
        force_peak: peak,
        normal_rmse: rms(&normal_err),
        no_solution,
    }
}

#[test]
fn tsmcspo_tracks_the_path_and_estimates_the_contact_force() {
    // The identified model (friction 30 % low, masses 10-12 % off); the
    // same with its friction fitted from a slow sweep of each joint; with
    // the sweep's local gravity correction as well; and, as a reference,
    // the identified model with the true friction.
    let truth = CrsA465Params::default();
    let r = run(0.0005, crs_identify::datasheet(&truth));
    let swept_model = swept(&truth, false);
    let swept_friction = run(0.0005, swept_model);
    let both = run(0.0005, swept(&truth, true));
    let mut exact = crs_identify::datasheet(&truth);
    exact.viscous = truth.viscous;
    exact.coulomb = truth.coulomb;
    let known = run(0.0005, exact);
    println!(
        "friction from the sweep: Coulomb {:.2?} (true {:.2?}), viscous {:.2?} (true {:.2?})",
        swept_model.coulomb.as_slice(),
        truth.coulomb.as_slice(),
        swept_model.viscous.as_slice(),
        truth.viscous.as_slice()
    );
    for (label, r) in [
        ("identified model", &r),
        ("friction from a sweep", &swept_friction),
        ("friction and local gravity from a sweep", &both),
        ("friction known", &known),
    ] {
        println!(
            "A465 TSMCSPO, {label}: free-motion tool error max {:.3} mm, RMS {:.3} mm; \
             contact force estimate RMSE {:.2} N = {:.2} % of the {:.1} N peak \
             (normal alone {:.2} N); {} ticks without an IK solution",
            r.free_max * 1e3,
            r.free_rms * 1e3,
            r.force_rmse,
            100.0 * r.force_rmse / r.force_peak,
            r.force_peak,
            r.normal_rmse,
            r.no_solution
        );
        assert_eq!(r.no_solution, 0);
        assert!(r.free_max < 1e-3, "{} m", r.free_max);
        assert!(r.force_peak > 20.0, "no contact: {} N", r.force_peak);
    }
    // Measured: 19.1 % of peak with the identified model, 10.05 % with the
    // friction from the sweep, 10.1 % with the true friction, 2.9 % with the
    // sweep's friction and local gravity correction (the target is
    // 10 %). Bounds a little above the measured.
    assert!(
        r.force_rmse <= 0.22 * r.force_peak,
        "{} N of {} N",
        r.force_rmse,
        r.force_peak
    );
    for (r, bound) in [(&swept_friction, 0.11), (&known, 0.11), (&both, 0.05)] {
        assert!(
            r.force_rmse <= bound * r.force_peak,
            "{} N of {} N",
            r.force_rmse,
            r.force_peak
        );
    }
    for i in 0..6 {
        assert!((swept_model.coulomb[i] - truth.coulomb[i]).abs() < 0.05 * truth.coulomb[i]);
    }
}

#[test]
fn the_start_joints_reach_the_start_pose() {
    let q = start_joints();
    let p = crs_a465::chain().forward(&q);
    assert!((p.translation.vector - start_pose().translation.vector).norm() < 1e-9);
    let (lo, hi) = crs_a465::limits();
    assert!((0..6).all(|i| q[i] > lo[i] && q[i] < hi[i]), "{q}");
    let _: Joints = q;
}
