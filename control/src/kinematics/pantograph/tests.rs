use super::jacobian::{PantographJacobian, Twist};
use super::*;
use nalgebra::{Matrix3, Point3};
use proptest::prelude::*;

/// The handle vertical, `O8` 25 cm in front of the base between the planes.
fn home(p: &PantographParams) -> Isometry3<f64> {
    p.home()
}

/// Poses within ±7 cm, ±5 cm (height) and ±0.25 rad of home (scaled with the device).
fn poses() -> impl Strategy<Value = (f64, f64, f64, f64, f64, f64)> {
    (
        -0.07f64..0.07,
        -0.07f64..0.07,
        -0.05f64..0.05,
        -0.25f64..0.25,
        -0.25f64..0.25,
        -0.25f64..0.25,
    )
}

fn pose_of(p: &PantographParams, u: (f64, f64, f64, f64, f64, f64)) -> Isometry3<f64> {
    let scale = p.l1 / 0.025;
    let h = home(p);
    let t = h.translation.vector + Vector3::new(u.0, u.1, u.2) * scale;
    let r = UnitQuaternion::from_scaled_axis(Vector3::new(u.3, u.4, u.5)) * h.rotation;
    Isometry3::from_parts(Translation3::from(t), r)
}

fn rot(pose: &Isometry3<f64>) -> Matrix3<f64> {
    *pose.rotation.to_rotation_matrix().matrix()
}

/// Twist `[v; ω]` from central differences of two poses `2h` apart.
fn twist_between(
    plus: &Isometry3<f64>,
    minus: &Isometry3<f64>,
    mid: &Isometry3<f64>,
    h: f64,
) -> Twist {
    let v = (plus.translation.vector - minus.translation.vector) / (2.0 * h);
    let w: Matrix3<f64> = (rot(plus) - rot(minus)) / (2.0 * h) * rot(mid).transpose();
    let omega = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
    Twist::from([v.x, v.y, v.z, omega.x, omega.y, omega.z])
}

/// A pose moved by the twist `t` for time `h` (`ω` in the base frame).
fn moved(pose: &Isometry3<f64>, t: &Twist, h: f64) -> Isometry3<f64> {
    let v = Vector3::new(t[0], t[1], t[2]);
    let w = Vector3::new(t[3], t[4], t[5]);
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + v * h),
        UnitQuaternion::from_scaled_axis(w * h) * pose.rotation,
    )
}

#[test]
fn home_has_the_handle_down_between_the_planes() {
    let p = PantographParams::default();
    let q = inverse(&p, &home(&p)).expect("home is reachable");
    let s = forward(&p, &q).expect("consistent");
    assert!(
        (s.j8 - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12,
        "{}",
        s.j8
    );
    let d = (s.bottom.tip_base() - s.top.tip_base()).norm();
    assert!((d - 0.16).abs() < 1e-12, "{d}");
    assert!((s.pose.translation.vector - home(&p).translation.vector).norm() < 1e-12);
    // Symmetric linkage, tip on the base's x axis: q2 = −q3 mirrored about the centre line.
    assert!(q[2] > 0.0 && q[1] < 0.0 && q[0].abs() < 1e-12, "{q}");
    // The roll encoder's zero is the home pose (it read 0.87 rad before the zero was set).
    assert!(q[6].abs() < 1e-12, "{q}");
    let raw = PantographParams {
        roll_zero: 0.0,
        ..p
    };
    let q_raw = inverse(&raw, &home(&raw)).unwrap();
    assert!((q_raw[6] - p.roll_zero).abs() < 1e-12 && p.roll_zero.abs() > 0.5);
    assert_eq!(p.scaled(100.0).roll_zero, p.roll_zero);
    let [x, y, z, yaw, pitch, roll] = s.coordinates();
    assert!((x - 0.25).abs() < 1e-12 && y.abs() < 1e-12 && (z - 0.2275).abs() < 1e-12);
    assert!(yaw.abs() < 1e-12 && pitch.abs() < 1e-12 && (roll + FRAC_PI_2).abs() < 1e-12);
}

#[test]
fn default_tip_check_is_the_thesis_14_4_to_17_6_cm() {
    let p = PantographParams::default();
    let mut q = inverse(&p, &home(&p)).unwrap();
    q[0] += 0.5; // top plane tilted: its tip leaves the handle's length.
    match forward(&p, &q) {
        Err(PantographError::TipDistance { distance, min, max }) => {
            assert!((min - 0.144).abs() < 1e-12 && (max - 0.176).abs() < 1e-12);
            assert!(!(distance > min && distance < max), "{distance}");
        }
        other => panic!("expected a tip-distance error, got {other:?}"),
    }
}

#[test]
fn non_finite_readings_are_named() {
    let p = PantographParams::default();
    let mut q = inverse(&p, &home(&p)).unwrap();
    q[4] = f64::NAN;
    assert_eq!(
        forward(&p, &q),
        Err(PantographError::NotFinite { index: 4 })
    );
    assert!(PantographParams { l3: -1.0, ..p }.validate().is_err());
    assert!(p.validate().is_ok());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    /// The two chains of each five-bar meet at the tip: the pseudo-serial
    /// chain's tip (Table 3.1 with θ3 from the closure) is `l3` from `O2` and
    /// `l4` from `O4` of the other chain, over random joint sets.
    #[test]
    fn the_two_chains_meet_at_the_tip(
        q1 in -0.8f64..0.8, q2 in -2.4f64..0.0, q3 in 0.0f64..2.4, top in any::<bool>(),
    ) {
        let p = PantographParams::default();
        let side = if top { Side::Top } else { Side::Bottom };
        match five_bar(&p, side, q1, q2, q3) {
            Ok(fb) => {
                let tip = fb.tip_base();
                let o2 = fb.plane * Point3::new(p.l2 * q3.cos(), p.l2 * q3.sin(), 0.0);
                let o4 = fb.plane
                    * Point3::new(p.l5 * q2.cos(), -2.0 * p.l1 + p.l5 * q2.sin(), 0.0);
                prop_assert!(((tip - o2.coords).norm() - p.l3).abs() < 1e-12);
                prop_assert!(((tip - o4.coords).norm() - p.l4).abs() < 1e-12);
                prop_assert!((fb.to_base(&fb.tip) - tip).norm() < 1e-12);
                // The tip lies in the plane through O1 (the layer offsets cancel).
                let n = fb.plane.rotation * Vector3::z();
                prop_assert!((tip - fb.plane.translation.vector).dot(&n).abs() < 1e-12);
            }
            Err(PantographError::NoClosure { elbow_distance, .. }) => {
                prop_assert!(elbow_distance > p.l3 + p.l4 || elbow_distance < (p.l3 - p.l4).abs());
            }
            Err(e) => prop_assert!(false, "{e}"),
        }
    }

    /// FK ∘ IK returns the pose, in metres and in centimetres.
    #[test]
    fn forward_of_inverse_is_the_pose(u in poses(), cm in any::<bool>()) {
        let scale = if cm { 100.0 } else { 1.0 };
        let p = PantographParams::default().scaled(scale);
        let target = pose_of(&p, u);
        let q = inverse(&p, &target).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let s = forward(&p, &q).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let dp = (s.pose.translation.vector - target.translation.vector).norm();
        let dr = (rot(&s.pose) - rot(&target)).abs().max();
        prop_assert!(dp < 1e-9 * scale && dr < 1e-9, "{dp} {dr}");
        let d = (s.bottom.tip_base() - s.top.tip_base()).norm();
        prop_assert!((d - 2.0 * p.l8).abs() < 1e-9 * scale);
    }

    /// The Jacobian against central differences of the forward kinematics,
    /// in metres and in centimetres: for each unit twist `e_i`, the joint
    /// motion `q̇ = H e_i` moves the FK pose by `e_i` (and `J q̇ = e_i`), and
    /// `H e_i` is the central difference of the inverse kinematics along `e_i`.
    #[test]
    fn jacobian_matches_finite_differences(u in poses(), cm in any::<bool>()) {
        let scale = if cm { 100.0 } else { 1.0 };
        let p = PantographParams::default().scaled(scale);
        let target = pose_of(&p, u);
        let q = inverse(&p, &target).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let jac = PantographJacobian::at(&p, &q).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let h = 1e-6;
        for i in 0..6 {
            let e = Twist::ith(i, 1.0);
            let qdot = jac.inverse * e;
            let plus = forward(&p, &(q + qdot * h)).unwrap().pose;
            let minus = forward(&p, &(q - qdot * h)).unwrap().pose;
            let fd = twist_between(&plus, &minus, &target, h);
            prop_assert!((fd - e).norm() < 1e-6, "FK along H e_{i}: {fd}");
            prop_assert!((jac.twist(&qdot) - e).norm() < 1e-9, "J H ≠ I in column {i}");
            let qp = inverse(&p, &moved(&target, &e, h)).unwrap();
            let qm = inverse(&p, &moved(&target, &e, -h)).unwrap();
            let dq = (qp - qm) / (2.0 * h);
            prop_assert!((dq - qdot).norm() < 1e-6 * (1.0 + qdot.norm()), "IK along e_{i}: {dq} vs {qdot}");
        }
    }

    /// `τ = Jᵀ F` does the wrench's work along every motion the linkage can
    /// make: `Hᵀ τ = F`.
    #[test]
    fn torques_balance_the_wrench(u in poses(), f in proptest::array::uniform6(-10.0f64..10.0)) {
        let p = PantographParams::default();
        let q = inverse(&p, &pose_of(&p, u)).unwrap();
        let jac = PantographJacobian::at(&p, &q).unwrap();
        let f = Twist::from(f);
        let tau = jac.torques(&f);
        prop_assert!((jac.inverse.transpose() * tau - f).norm() < 1e-9 * (1.0 + f.norm()));
    }

    /// Anywhere in joint space: a value or a named error, never NaN.
    #[test]
    fn never_nan(q in proptest::array::uniform7(-3.2f64..3.2)) {
        let p = PantographParams::default();
        let q = Joints::from(q);
        if let Ok(s) = forward(&p, &q) {
            prop_assert!(s.coordinates().iter().all(|v| v.is_finite()));
            if let Ok(j) = PantographJacobian::at_state(&p, &s) {
                prop_assert!(j.jacobian.iter().chain(j.inverse.iter()).all(|v| v.is_finite()));
            }
        }
    }
}

/// A vertical handle whose tips are `reach` from the top pivot `O1` (both
/// linkages in the same planar configuration).
fn vertical_at_reach(p: &PantographParams, reach: f64) -> Result<Joints, PantographError> {
    let x = (reach * reach - p.l1 * p.l1).sqrt();
    let pose = Isometry3::from_parts(
        Translation3::new(x, 0.0, (p.height_top + p.height_bottom) / 2.0),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -FRAC_PI_2),
    );
    inverse(p, &pose)
}

#[test]
fn stretched_and_folded_linkages_are_finite_or_named() {
    // Link 3 in line with link 2: fully stretched (reach l2 + l3) and folded
    // back (reach l3 − l2), approached down to the exact singularity.
    let p = PantographParams::default();
    let f = Twist::from([1.0, -2.0, 3.0, 0.1, 0.2, -0.3]);
    let mut named = 0;
    for (label, edge, sign) in [
        ("stretched", p.l2 + p.l3, -1.0),
        ("folded", p.l3 - p.l2, 1.0),
    ] {
        for delta in [1e-2, 1e-4, 1e-8, 1e-12, 0.0] {
            let reach = edge * (1.0 + sign * delta);
            let q = match vertical_at_reach(&p, reach) {
                Ok(q) => q,
                Err(e) => {
                    assert!(
                        matches!(e, PantographError::OutOfReach { .. }),
                        "{label} {delta}: {e}"
                    );
                    named += 1;
                    continue;
                }
            };
            assert!(q.iter().all(|v| v.is_finite()), "{label} {delta}: {q}");
            match PantographJacobian::at(&p, &q) {
                Ok(j) => {
                    let tau = j.torques(&f);
                    assert!(tau.iter().all(|v| v.is_finite()), "{label} {delta}: {tau}");
                    // ‖Jᵀ‖ is at most 1/σ_min(H): bounded by the linkage's size.
                    assert!(
                        tau.norm() < 100.0 * f.norm(),
                        "{label} {delta}: {}",
                        tau.norm()
                    );
                }
                Err(e) => {
                    assert!(
                        matches!(
                            e,
                            PantographError::Singular {
                                kind: Singularity::LinksAligned,
                                ..
                            }
                        ),
                        "{label} {delta}: {e}"
                    );
                    named += 1;
                }
            }
        }
    }
    // H grows like δ^(−1/2) towards the edge while τ stays bounded; the
    // exact edges themselves are refused by name.
    assert!(named >= 2, "{named}");
}

#[test]
fn closure_boundary_is_named() {
    // The default linkage always closes (its elbows are at most
    // 2 l1 + l2 + l5 = 41 cm < l3 + l4 apart); shorter distal links can fail.
    let p = PantographParams {
        l3: 0.18,
        l4: 0.18,
        ..PantographParams::default()
    };
    // Elbows pulled apart beyond l3 + l4: no closure.
    assert!(matches!(
        five_bar(&p, Side::Top, 0.0, -FRAC_PI_2, FRAC_PI_2),
        Err(PantographError::NoClosure { .. })
    ));
    // Elbows exactly l3 + l4 apart (symmetric, q2 = −q3): the distal links
    // are aligned; FK is finite, the Jacobian says why it cannot be had.
    let (l1, l2) = (p.l1, p.l2);
    // O2 = l2 (cos q, sin q), O4 = (l2 cos q, −2 l1 − l2 sin q): distance 2 l1 + 2 l2 sin q.
    let q = ((p.l3 + p.l4 - 2.0 * l1) / (2.0 * l2)).asin();
    let fb = five_bar(&p, Side::Top, 0.0, -q, q).expect("boundary closes");
    assert!(fb.theta3.is_finite() && fb.tip_base().iter().all(|v| v.is_finite()));
    let bottom = five_bar(&p, Side::Bottom, 0.0, -q, q).unwrap();
    let state = TwinState {
        top: fb,
        bottom,
        j8: Vector3::new(0.0, 0.0, -1.0),
        q5: 0.0,
        q6: 0.0,
        q4: 0.0,
        theta4: 0.0,
        pose: Isometry3::identity(),
    };
    assert!(matches!(
        jacobian::inverse_jacobian(&p, &state),
        Err(PantographError::Singular {
            kind: Singularity::DistalAligned,
            ..
        })
    ));
}

#[test]
fn links_in_line_are_named() {
    // Link 3 exactly in line with link 2 (θ3 = 0): the joint rate for a tip
    // motion along the links is unbounded, so the Jacobian is refused.
    let p = PantographParams::default();
    let mut fb = five_bar(&p, Side::Top, 0.0, -0.5, 0.0).unwrap();
    fb.o2 = Point2::new(p.l2, 0.0);
    fb.tip = Point2::new(p.l2 + p.l3, 0.0);
    let bottom = fb;
    let state = TwinState {
        top: fb,
        bottom,
        j8: Vector3::new(0.0, 0.0, -1.0),
        q5: 0.0,
        q6: 0.0,
        q4: 0.0,
        theta4: 0.0,
        pose: Isometry3::identity(),
    };
    assert!(matches!(
        jacobian::inverse_jacobian(&p, &state),
        Err(PantographError::Singular {
            kind: Singularity::LinksAligned,
            ..
        })
    ));
}
