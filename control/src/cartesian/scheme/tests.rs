use super::*;
use crate::kinematics::dls::Damping;

#[test]
fn defaults_validate_and_bad_gains_are_named() {
    assert!(SchemeParams::default().validate().is_ok());
    let mut p = SchemeParams::default();
    p.peb_ki[3] = -1.0;
    let e = SlaveScheme::new(p).unwrap_err();
    assert!(
        matches!(
            e,
            ControlError::OutOfRange {
                joint: 3,
                name: "scheme.peb_ki",
                ..
            }
        ),
        "{e}"
    );
    let mut p = SchemeParams::default();
    p.master_cutoff[0] = f64::NAN;
    assert!(MasterScheme::new(&p).is_err());
}

#[test]
fn peb_pushes_along_the_velocity_error_through_jt() {
    let q = Joints::from([0.1, 0.4, 0.6, 0.2, 0.8, -0.3]);
    let jac = CrsJacobian::at(
        &q,
        &Damping {
            threshold: 0.02,
            max: 0.05,
        },
    );
    let mut s = SlaveScheme::new(SchemeParams::with(CartesianScheme::Peb(
        PebForm::VelocityPi,
    )))
    .unwrap();
    let pose = crs_a465::chain().forward(&q);
    let twist = Twist::from([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let input = SlaveInput {
        theta: &q,
        jacobian: &jac,
        reference: &pose,
        desired_twist: &twist,
        joint_reference: &q,
        wave: &Twist::zeros(),
        engaged: true,
        scale: 1.0,
        gravity: &Joints::zeros(),
        dt: 1e-3,
    };
    let out = s.step(&input);
    // At rest: F_s = (K_i dt + K_pi) ẋ_sd along x, τ = Jᵀ F_s.
    let expected = 0.1 * (3000.0 * 1e-3 + 30.0);
    assert!((out.force[0] - expected).abs() < 1e-9, "{}", out.force);
    assert!((out.torque - jac.jacobian.transpose() * out.force).norm() < 1e-9);
    // The master renders −F_s when sent as the wrench.
    let mut m = MasterScheme::new(&SchemeParams::with(CartesianScheme::Peb(
        PebForm::VelocityPi,
    )))
    .unwrap();
    let r = m.step(
        &Twist::zeros(),
        &(-out.force),
        &Twist::zeros(),
        true,
        true,
        1e-3,
    );
    assert_eq!(r.channel, -out.force);
    let pressed = m.step(
        &Twist::zeros(),
        &(-out.force),
        &Twist::zeros(),
        true,
        false,
        1e-3,
    );
    assert_eq!(pressed.channel, Twist::zeros());
}
