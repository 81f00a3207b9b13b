use super::*;
use teleop_control::kinematics::pantograph::jacobian::PantographJacobian;

fn home() -> Isometry3<f64> {
    PantographParams::default().home()
}

fn offset(pose: &Isometry3<f64>, d: Vector3<f64>, r: Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + d),
        UnitQuaternion::from_scaled_axis(r) * pose.rotation,
    )
}

#[test]
fn with_no_input_the_energy_is_conserved() {
    // Frictionless, no hand, motors off, thrown with a twist: the kinetic
    // energy stays put while the linkage's inertia seen at the handle changes.
    let p = PantographDeviceParams::default().frictionless();
    let start = offset(
        &home(),
        Vector3::new(0.02, -0.03, 0.01),
        Vector3::new(0.1, 0.0, 0.2),
    );
    let mut d = PantographDevice::new(p, CartesianHand::none(), start).unwrap();
    d.x = pack(&start, &Twist::from([0.05, 0.08, -0.03, 0.4, -0.3, 1.0]));
    let e0 = d.kinetic_energy();
    let (mut lo, mut hi) = (e0, e0);
    let q0 = d.joints();
    for _ in 0..300 {
        d.step(&Joints::repeat(1.0), 1e-3);
        let e = d.kinetic_energy();
        lo = lo.min(e);
        hi = hi.max(e);
    }
    // The handle moved several centimetres and the joints turned: a
    // configuration-dependent inertia, not a trivial case.
    assert!((d.joints() - q0).abs().max() > 0.05, "{}", d.joints() - q0);
    assert!((d.pose().translation.vector - start.translation.vector).norm() > 0.01);
    assert!((hi - lo) / e0 < 1e-5, "energy {e0} drifted to [{lo}, {hi}]");
    // The Cartesian inertia is not that of the handle alone: the motors'
    // inertia through H dominates.
    assert!(e0 > 0.5 * p.handle_mass * 0.1f64.powi(2) * 1.5, "{e0}");
}

#[test]
fn friction_only_takes_energy_out() {
    let p = PantographDeviceParams::default();
    let mut d = PantographDevice::new(p, CartesianHand::none(), home()).unwrap();
    d.x = pack(&home(), &Twist::from([0.1, 0.0, 0.05, 0.0, 0.0, 2.0]));
    let e0 = d.kinetic_energy();
    let mut last = e0;
    for _ in 0..200 {
        d.step(&Joints::zeros(), 1e-3);
        let e = d.kinetic_energy();
        assert!(e <= last + 1e-12 * last.max(1e-9), "{e} > {last}");
        last = e;
    }
    assert!(last < 0.9 * e0, "{last} of {e0}");
}

#[test]
fn motor_torques_jt_f_balance_an_external_wrench() {
    // Static force balance: the handle pushed by a known wrench F and the
    // motors commanding τ = Jᵀ(−F) stays at rest (Hᵀ τ = −F exactly).
    let p = PantographDeviceParams::default();
    let start = offset(
        &home(),
        Vector3::new(-0.03, 0.04, 0.02),
        Vector3::new(0.0, 0.15, -0.2),
    );
    let mut d = PantographDevice::new(p, CartesianHand::none(), start).unwrap();
    d.set_amplifiers(true);
    let f = Twist::from([0.8, -0.5, 0.6, 0.02, -0.03, 0.05]);
    let jac = PantographJacobian::at(&p.geometry, &d.joints()).unwrap();
    let tau = jac.torques(&(-f));
    assert!((jac.inverse.transpose() * tau + f).norm() < 1e-9);
    for _ in 0..500 {
        d.step_with(&tau, 1e-3, |_, _| f);
    }
    let moved = (d.pose().translation.vector - start.translation.vector).norm();
    let turned = (d.pose().rotation * start.rotation.inverse()).angle();
    assert!(moved < 1e-9 && turned < 1e-9, "{moved} m, {turned} rad");
    // The same torque without the external wrench accelerates the handle
    // along −F: the balance is not trivial.
    let mut free = PantographDevice::new(p, CartesianHand::none(), start).unwrap();
    free.set_amplifiers(true);
    free.step(&tau, 1e-3);
    let v = free.twist();
    assert!(
        v.fixed_rows::<3>(0).dot(&(-f.fixed_rows::<3>(0))) > 0.0,
        "{v}"
    );
}

#[test]
fn the_hand_spring_balances_the_motor_force() {
    // The hand holds home; the motors push with F through Jᵀ. At rest the
    // hand's spring carries F: K Δp = F.
    let p = PantographDeviceParams::default();
    let hand = CartesianHand::relaxed(CartesianScript::hold(home()));
    let (k, kr) = (hand.stiffness, hand.rotational_stiffness);
    let mut d = PantographDevice::new(p, hand, home()).unwrap();
    d.set_amplifiers(true);
    let f = Twist::from([1.0, -0.6, 0.5, 0.0, 0.0, 0.01]);
    for _ in 0..3000 {
        let jac = PantographJacobian::at(&p.geometry, &d.encoders()).unwrap();
        d.step(&jac.torques(&f), 1e-3);
    }
    let dp = d.pose().translation.vector - home().translation.vector;
    let dr = (d.pose().rotation * home().rotation.inverse()).scaled_axis();
    let expect = Vector3::new(f[0], f[1], f[2]) / k;
    // Coulomb friction (≤ 8 mN·m per joint) and the encoder quantisation in
    // the Jacobian leave a few per cent.
    assert!(
        (dp - expect).norm() < 0.05 * expect.norm(),
        "{dp} vs {expect}"
    );
    assert!((dr.z - f[5] / kr).abs() < 0.1 * f[5] / kr, "{dr}");
}

#[test]
fn encoders_are_quantised_and_pass_the_tip_check() {
    let p = PantographDeviceParams::default();
    let start = offset(
        &home(),
        Vector3::new(0.05, 0.06, -0.03),
        Vector3::new(0.2, -0.1, 0.3),
    );
    let d = PantographDevice::new(p, CartesianHand::none(), start).unwrap();
    let res = std::f64::consts::TAU / 2000.0;
    let e = d.encoders();
    assert!((e - d.joints()).abs().max() <= res / 2.0 + 1e-15);
    let s = pantograph::forward(&p.geometry, &e).expect("quantised readings still close");
    assert!((s.pose.translation.vector - start.translation.vector).norm() < 2e-3);
}

#[test]
fn amplifiers_off_or_a_nan_command_give_no_torque() {
    let p = PantographDeviceParams::default();
    let mut d = PantographDevice::new(p, CartesianHand::none(), home()).unwrap();
    d.step(&Joints::repeat(0.1), 1e-3);
    assert_eq!(d.applied_torque(), Joints::zeros());
    d.set_amplifiers(true);
    let mut t = Joints::repeat(5.0);
    t[2] = f64::NAN;
    d.step(&t, 1e-3);
    let a = d.applied_torque();
    assert_eq!(a[2], 0.0);
    assert_eq!(a[0], 0.235);
    assert_eq!(a[6], 0.1);
}

#[test]
fn the_hand_carries_the_unpowered_handle_along_its_script() {
    let p = PantographDeviceParams::default();
    let target = offset(
        &home(),
        Vector3::new(0.06, -0.05, 0.03),
        Vector3::new(0.0, 0.0, 0.4),
    );
    let script = CartesianScript {
        waypoints: vec![(0.2, home()), (1.2, target)],
        button: vec![(0.5, 0.6)],
    };
    let mut d = PantographDevice::new(p, CartesianHand::relaxed(script), home()).unwrap();
    let mut pressed = 0;
    for _ in 0..1800 {
        d.step(&Joints::zeros(), 1e-3);
        pressed += usize::from(d.button());
    }
    assert!((99..=101).contains(&pressed), "{pressed} ms");
    let err = (d.pose().translation.vector - target.translation.vector).norm();
    let rot = (d.pose().rotation * target.rotation.inverse()).angle();
    // Friction against the relaxed grip: within a few millimetres / degrees.
    assert!(err < 3e-3 && rot < 0.05, "{err} m, {rot} rad");
}

#[test]
fn the_stops_keep_the_handle_in_reach() {
    // The hand pulls (about 30 N) for a target 10 cm past three faces of
    // the box: the stops hold the handle near the edge, where the
    // kinematics still solve.
    let p = PantographDeviceParams::default();
    let far = offset(&home(), Vector3::new(0.19, 0.2, -0.16), Vector3::zeros());
    let mut d = PantographDevice::new(
        p,
        CartesianHand::relaxed(CartesianScript::hold(far)),
        home(),
    )
    .unwrap();
    for _ in 0..2000 {
        d.step(&Joints::zeros(), 1e-3);
    }
    let dp = d.pose().translation.vector - home().translation.vector;
    for i in 0..3 {
        assert!(dp[i].abs() < p.stop_box[i] + 0.005, "{dp}");
    }
    assert!(pantograph::forward(&p.geometry, &d.encoders()).is_ok());
}
