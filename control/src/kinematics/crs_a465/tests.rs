use super::*;
use nalgebra::{Matrix3, UnitQuaternion};
use proptest::prelude::*;

fn same_pose(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let dp = (a.translation.vector - b.translation.vector).norm();
    let dr = (rotation(a) - rotation(b)).abs().max();
    (dp, dr)
}

#[test]
fn home_pose_has_the_upper_arm_up_and_the_forearm_forward() {
    // θ = 0: the wrist centre is a2 above the shoulder and d4 in front of it.
    let frames = chain().frames(&Joints::zeros());
    let wc = frames[3].translation.vector;
    assert!(
        (wc - Vector3::new(0.3302, 0.0, 0.3302 + 0.3048)).norm() < 1e-12,
        "{wc}"
    );
}

fn joints_within_limits() -> impl Strategy<Value = Joints> {
    let (lo, hi) = limits();
    proptest::array::uniform6(0.0f64..1.0)
        .prop_map(move |u| Joints::from_fn(|i, _| lo[i] + (hi[i] - lo[i]) * u[i]))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    /// FK ∘ IK: every reachable solution reproduces the pose to 1e-9 m and
    /// 1e-9 in the rotation matrix; the configuration the pose came from is
    /// among the eight, and the selector picks it (no motion needed).
    #[test]
    fn every_solution_reproduces_the_pose(q in joints_within_limits()) {
        let c = chain();
        let target = c.forward(&q);
        let sols = inverse(&target, &q);
        for s in &sols {
            prop_assert!(s.q.iter().all(|v| v.is_finite()), "{s:?}");
            let (dp, dr) = same_pose(&c.forward(&s.q), &target);
            prop_assert!(dp < 1e-9 && dr < 1e-9, "{:?} {:?}: {dp} m, {dr}", s.waist, s.elbow);
        }
        let found = sols.iter().any(|s| (s.q - q).abs().max() < 1e-7);
        prop_assert!(found, "{q} not among {:?}", sols.map(|s| s.q));
        let best = select(&sols, &q).expect("the pose came from a feasible configuration");
        prop_assert!((sols[best].q - q).abs().max() < 1e-7);
    }

    /// Eqs 2.4-2.5 against central differences of FK, in metres and in
    /// centimetres (the unit error of 001 §5.6 would fail one of them).
    #[test]
    fn jacobian_matches_finite_differences_in_any_unit(q in joints_within_limits(), cm in any::<bool>()) {
        let c = if cm { chain().scaled(100.0) } else { chain() };
        let j = c.jacobian(&q);
        let h = 1e-6;
        for i in 0..6 {
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let (tp, tm) = (c.forward(&qp), c.forward(&qm));
            let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            // ω from Ṙ Rᵀ, the skew-symmetric rate of the rotation.
            let rdot = (rotation(&tp) - rotation(&tm)) / (2.0 * h);
            let w: Matrix3<f64> = rdot * rotation(&c.forward(&q)).transpose();
            let omega = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
            let scale = if cm { 100.0 } else { 1.0 };
            prop_assert!((j.fixed_view::<3, 1>(0, i) - v).norm() < 1e-6 * scale, "joint {i} linear");
            prop_assert!((j.fixed_view::<3, 1>(3, i) - omega).norm() < 1e-6, "joint {i} angular");
        }
    }
}

#[test]
fn waist_singularity_keeps_the_previous_waist_angle() {
    // Tool pointing up with the wrist centre on the waist axis.
    let c = chain();
    let target = Isometry3::from_parts(
        nalgebra::Translation3::new(0.0, 0.0, 0.3302 + 0.40 + 0.127),
        UnitQuaternion::identity(),
    );
    let previous = Joints::from([0.3, 0.0, 0.0, 0.0, 0.5, 0.0]);
    let sols = inverse(&target, &previous);
    assert!(sols.iter().all(|s| s.singular));
    for s in &sols {
        assert!(s.q.iter().all(|v| v.is_finite()), "{s:?}");
        assert!((wrap(s.q[0] - 0.3)).abs() < 1e-12 || (wrap(s.q[0] - 0.3 - PI)).abs() < 1e-12);
        let (dp, dr) = same_pose(&c.forward(&s.q), &target);
        assert!(dp < 1e-9 && dr < 1e-9);
    }
}

#[test]
fn wrist_singularity_splits_theta4_plus_theta6() {
    let c = chain();
    let q = Joints::from([0.2, 0.3, 0.4, 0.7, 0.0, 0.5]);
    let sols = inverse(&c.forward(&q), &q);
    let best = select(&sols, &q).expect("feasible");
    let s = sols[best];
    assert!(s.singular);
    assert!(
        (s.q[3] - 0.6).abs() < 1e-9 && (s.q[5] - 0.6).abs() < 1e-9,
        "{}",
        s.q
    );
    let (dp, dr) = same_pose(&c.forward(&s.q), &c.forward(&q));
    assert!(dp < 1e-9 && dr < 1e-9);
}

#[test]
fn out_of_reach_means_no_motion() {
    let far = Isometry3::translation(2.0, 0.0, 0.3);
    let sols = inverse(&far, &Joints::zeros());
    assert!(sols.iter().all(|s| !s.feasible));
    assert_eq!(select(&sols, &Joints::zeros()), None);
}

#[test]
fn the_workspace_boundary_is_reached_without_nan() {
    // Arm stretched straight (ψ = 0): the elbow solutions coincide.
    let c = chain();
    let q = Joints::from([0.1, 0.2, -FRAC_PI_2, 0.3, 0.4, 0.5]);
    let sols = inverse(&c.forward(&q), &q);
    for s in &sols {
        assert!(s.q.iter().all(|v| v.is_finite()), "{s:?}");
        let (dp, _) = same_pose(&c.forward(&s.q), &c.forward(&q));
        assert!(dp < 1e-6, "{dp}");
    }
}

#[test]
fn a_joint_limit_makes_a_solution_infeasible() {
    // θ2 = 85°: reachable with θ2 = 85° (feasible) and with the other elbow,
    // whose shoulder angle lies outside ±90° for this pose.
    let c = chain();
    let q = Joints::from([0.0, 85f64.to_radians(), 0.5, 0.0, 0.6, 0.0]);
    let sols = inverse(&c.forward(&q), &q);
    assert!(sols.iter().any(|s| s.feasible) && sols.iter().any(|s| !s.feasible));
    let (lo, hi) = limits();
    for s in sols.iter().filter(|s| s.feasible) {
        assert!((0..6).all(|i| s.q[i] >= lo[i] - 1e-12 && s.q[i] <= hi[i] + 1e-12));
    }
}
