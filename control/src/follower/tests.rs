use super::*;
use nalgebra::Vector1;

fn controller(gamma: f64) -> FollowerController<1> {
    let dt = 1e-3;
    let spo = SpoGains::from_pole(Vector1::new(40.0), Vector1::new(0.1), dt).unwrap();
    let tsmc = TsmcGains {
        beta: Vector1::new(15.0),
        r: Vector1::new(0.7),
        delta: Vector1::new(1e-5),
        eta3: Vector1::new(5.0),
        gamma: Vector1::new(gamma),
        boundary_layer: Vector1::new(0.5),
    };
    let z = TargetImpedance {
        inertia: Vector1::new(0.05),
        damping: Vector1::new(1.0),
        stiffness: Vector1::new(1.0),
        force_gain: Vector1::new(0.02),
    };
    let model = FollowerModel {
        inertia: Vector1::new(2.0),
        damping: Vector1::new(10.0),
        torque_limit: Vector1::new(1e4),
    };
    FollowerController::new(model, z, ImpedanceFeedforward::Off, spo, tsmc, dt).unwrap()
}

/// A joint with 30 % more inertia, 50 % more damping and a constant external
/// torque than the nominal model holds a set point, and the reaction-torque
/// estimate converges to the external torque.
#[test]
fn rejects_constant_disturbance_and_estimates_it() {
    let mut c = controller(5.0);
    let (j, d, tau_ext) = (2.6, 15.0, 30.0);
    let (mut th, mut thd) = (0.0f64, 0.0f64);
    let target = 0.2;
    let leader = LeaderState {
        position: Vector1::new(target),
        velocity: Vector1::new(0.0),
        operator_torque: Vector1::new(0.0),
    };
    let mut last: Option<FollowerOutput<1>> = None;
    for _ in 0..10_000 {
        // An ideal actuator: it measures the torque requested last tick.
        let applied = last.map_or(0.0, |o| o.torque[0]);
        let o = c.step(
            &Vector1::new(th),
            &Vector1::new(2.0),
            &Vector1::new(0.0),
            &Vector1::new(applied),
            &leader,
            1e-3,
        );
        for _ in 0..10 {
            let thdd = (o.torque[0] - d * thd - tau_ext) / j;
            thd += thdd * 1e-4;
            th += thd * 1e-4;
        }
        last = Some(o);
    }
    assert!((th - target).abs() < 1e-4, "position {th}");
    let est = last.unwrap().reaction_torque[0];
    assert!((est - tau_ext).abs() < 0.02 * tau_ext, "estimate {est}");
}

#[test]
fn non_finite_input_is_reported_not_hidden_and_spares_the_observer() {
    let mut c = controller(5.0);
    let leader = LeaderState {
        position: Vector1::new(f64::NAN),
        velocity: Vector1::new(0.0),
        operator_torque: Vector1::new(0.0),
    };
    let o = c.step(
        &Vector1::new(0.0),
        &Vector1::new(2.0),
        &Vector1::new(0.0),
        &Vector1::new(0.0),
        &leader,
        1e-3,
    );
    assert!(
        o.torque[0].is_nan(),
        "a NaN torque must reach the station's check"
    );
    let good = LeaderState {
        position: Vector1::new(0.0),
        ..leader
    };
    let o = c.step(
        &Vector1::new(0.0),
        &Vector1::new(2.0),
        &Vector1::new(0.0),
        &Vector1::new(0.0),
        &good,
        1e-3,
    );
    assert!(o.torque[0].is_finite() && o.estimate.perturbation[0].is_finite());
}
/// A reference so large that the law's torque overflows to infinity is
/// passed on as non-finite (the station faults on it), never clamped to
/// full actuation as `clamp` would make it.
#[test]
fn an_infinite_torque_is_not_clamped_to_full_actuation() {
    let mut c = controller(5.0);
    let leader = LeaderState {
        position: Vector1::new(0.0),
        velocity: Vector1::new(f64::MAX),
        operator_torque: Vector1::new(0.0),
    };
    let o = c.step(
        &Vector1::new(0.0),
        &Vector1::new(2.0),
        &Vector1::new(0.0),
        &Vector1::new(0.0),
        &leader,
        1e-3,
    );
    assert!(!o.torque[0].is_finite(), "{}", o.torque[0]);
    assert!(
        o.estimate.perturbation[0].is_finite(),
        "the observer is spared"
    );
}

/// A cylinder locked by its valve's spool overlap holds a 50 N·m load:
/// the joint does not move and the request does not change, only the
/// measured actuator torque carries the load. The estimate, from the
/// observer fed with the measured torque, finds it.
#[test]
fn a_load_held_by_a_locked_actuator_is_estimated() {
    let mut c = controller(5.0);
    let leader = LeaderState {
        position: Vector1::new(0.0),
        velocity: Vector1::new(0.0),
        operator_torque: Vector1::new(0.0),
    };
    let mut est = 0.0;
    for _ in 0..3000 {
        let o = c.step(
            &Vector1::new(0.0),
            &Vector1::new(2.0),
            &Vector1::new(0.0),
            &Vector1::new(50.0),
            &leader,
            1e-3,
        );
        est = o.reaction_torque[0];
        assert!(o.torque[0].abs() < 1.0, "the request stays put");
    }
    assert!((est - 50.0).abs() < 0.5, "estimate {est}");
}

/// A joint tracking a slow ramp (0.2 rad/s) against seal Coulomb friction
/// of 20 N·m and no contact: the estimate fed with the measured actuator
/// torque reads the friction as reaction torque unless the friction the
/// model knows is taken out first (the bias of the tool sliding along the
/// wall in `ee-contact`).
#[test]
fn known_coulomb_friction_is_not_read_as_reaction_torque() {
    let run = |share: f64| {
        let friction = FrictionCompensation {
            coulomb: Vector1::new(20.0),
            estimate: share,
            feedforward: 0.0,
            velocity_width: 0.3f64.to_radians(),
            memory: Vector1::new(0.0),
        };
        let mut c = controller(5.0).with_friction(friction).unwrap();
        let (j, d, fc, v) = (2.0, 10.0, 20.0, 0.2);
        let (mut th, mut thd) = (0.0f64, 0.0f64);
        let mut applied = 0.0;
        let mut est = 0.0;
        for k in 0..4000 {
            let t = k as f64 * 1e-3;
            let leader = LeaderState {
                position: Vector1::new(v * t),
                velocity: Vector1::new(v),
                operator_torque: Vector1::new(0.0),
            };
            let o = c.step(
                &Vector1::new(th),
                &Vector1::new(j),
                &Vector1::new(0.0),
                &Vector1::new(applied),
                &leader,
                1e-3,
            );
            applied = o.torque[0];
            est = o.reaction_torque[0];
            for _ in 0..10 {
                let thdd = (applied - d * thd - fc * (thd / 1e-3).clamp(-1.0, 1.0)) / j;
                thd += thdd * 1e-4;
                th += thd * 1e-4;
            }
        }
        est
    };
    let (without, with) = (run(0.0), run(1.0));
    println!("τ̂_e while sliding: {without} N·m uncompensated, {with} N·m compensated");
    assert!((without - 20.0).abs() < 2.0, "uncompensated {without}");
    assert!(with.abs() < 2.0, "compensated {with}");
    assert!(FrictionCompensation::<1> {
        velocity_width: 0.0,
        ..FrictionCompensation::off()
    }
    .validate()
    .is_err());
}

/// Dahl's friction memory: a slip of 0.03° at 0.1°/s (a third of the
/// velocity law's width) brings the estimate's friction to within 1 % of
/// `F_c`, and it stays there while the joint stands; the velocity law takes
/// a third of it while the joint slides and none once it stands. A slip
/// back reverses it; a bad `x0` or a non-finite displacement is handled.
#[test]
fn friction_memory_follows_the_displacement() {
    let f = FrictionCompensation {
        coulomb: Vector1::new(36.0),
        estimate: 1.0,
        feedforward: 0.0,
        velocity_width: 0.3f64.to_radians(),
        memory: Vector1::new(0.005f64.to_radians()),
    };
    let slide = |c: &mut FollowerController<1>, v_deg_s: f64, ticks: usize| {
        let mut last = 0.0;
        for _ in 0..ticks {
            last = c.estimated_friction(&Vector1::new(v_deg_s.to_radians()), 1e-3)[0];
        }
        last
    };
    let mut dahl = controller(5.0).with_friction(f).unwrap();
    let sliding = slide(&mut dahl, 0.1, 300);
    let standing = slide(&mut dahl, 0.0, 1000);
    assert!((sliding - 36.0).abs() < 0.36, "sliding {sliding}");
    assert!((standing - sliding).abs() < 1e-12, "standing {standing}");
    let back = slide(&mut dahl, -0.1, 300);
    assert!((back + 36.0).abs() < 0.36, "back {back}");
    let velocity = FrictionCompensation {
        memory: Vector1::new(0.0),
        ..f
    };
    let mut law = controller(5.0).with_friction(velocity).unwrap();
    let sliding = slide(&mut law, 0.1, 200);
    let standing = slide(&mut law, 0.0, 1000);
    assert!(
        (sliding - 12.0).abs() < 0.5,
        "velocity law sliding {sliding}"
    );
    assert!(standing.abs() < 0.01, "velocity law standing {standing}");
    assert_eq!(f.memory_state(0, 0.5, f64::NAN), 0.5);
    assert!(FrictionCompensation::<1> {
        memory: Vector1::new(-1e-3),
        ..f
    }
    .validate()
    .is_err());
}
