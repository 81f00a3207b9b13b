use super::*;
use nalgebra::Vector1;

#[test]
fn eq34_design_gives_triple_pole() {
    let g = SpoGains::<1>::from_pole(Vector1::new(13.0), Vector1::new(1.0), 1e-3).unwrap();
    // Table 1 of 000: k1 = 39, k2 = 507 with eps0 = 1 (c = 13).
    assert!((g.k1[0] - 39.0).abs() < 1e-12);
    assert!((g.k2[0] - 507.0).abs() < 1e-9);
    assert!((g.alpha3[0] - (13.0f64 / 3.0).sqrt()).abs() < 1e-12);
    let (a, b, c) = g.char_poly(0);
    assert!((a - 39.0).abs() < 1e-9 && (b - 507.0).abs() < 1e-9 && (c - 2197.0).abs() < 1e-6);
}

#[test]
fn table1_alpha3_of_link2_is_refused() {
    let e = SpoGains::<1>::explicit(
        Vector1::new(39.0),
        Vector1::new(507.0),
        Vector1::new(1.0),
        Vector1::new(10.0),
        1e-3,
    )
    .unwrap_err();
    match e {
        ControlError::UnstableObserver {
            condition: ObserverCondition::Alpha3TooLarge { alpha3_squared, .. },
            ..
        } => assert!((alpha3_squared - 100.0).abs() < 1e-9),
        other => panic!("wrong error {other:?}"),
    }
    assert!(e.to_string().contains("unstable"));
}

#[test]
fn too_fast_poles_for_the_period_are_refused() {
    let e = SpoGains::<1>::from_pole(Vector1::new(2500.0), Vector1::new(1.0), 1e-3);
    assert!(matches!(
        e,
        Err(ControlError::UnstableObserver {
            condition: ObserverCondition::DiscreteUnstable { .. },
            ..
        })
    ));
    // The same pole is fine at a faster period.
    assert!(SpoGains::<1>::from_pole(Vector1::new(2500.0), Vector1::new(1.0), 1e-4).is_ok());
}

#[test]
fn discrete_triple_pole_is_at_one_minus_lambda_dt() {
    let (l, dt) = (40.0, 1e-3);
    let g = SpoGains::<1>::from_pole(Vector1::new(l), Vector1::new(0.5), dt).unwrap();
    let (a2, a1, a0) = g.discrete_char_poly(0, dt);
    let z = 1.0 - l * dt;
    // (z - z0)^3 = z^3 - 3 z0 z^2 + 3 z0^2 z - z0^3
    assert!((a2 + 3.0 * z).abs() < 1e-12);
    assert!((a1 - 3.0 * z * z).abs() < 1e-12);
    assert!((a0 + z * z * z).abs() < 1e-12);
}

/// Plant `ẍ = Ψ0` from rest (ū = 0), exact solution `x = Ψ0 t²/2`. Inside the
/// boundary layer, eq 35 with `Ψ(p) = Ψ0/p` gives `ψ̃(p) = −Ψ0 (p² + 3λp + 3λ²)/(p + λ)³`,
/// whose inverse transform is `ψ̂(t) − Ψ0 = −Ψ0 e^{−λt}(1 + λt + λ²t²/2)`.
#[test]
fn perturbation_error_follows_closed_form_and_vanishes() {
    let (lambda, dt, psi0) = (20.0, 1e-4, 3.0);
    let g = SpoGains::<1>::from_pole(Vector1::new(lambda), Vector1::new(1.0), dt).unwrap();
    let mut spo = Spo::new(g);
    let mut worst: f64 = 0.0;
    let steps = 20_000; // 2 s = 40 time constants
    for k in 0..=steps {
        let t = k as f64 * dt;
        let est = spo.observe(&Vector1::new(0.5 * psi0 * t * t));
        let lt = lambda * t;
        let expected = psi0 - psi0 * (-lt).exp() * (1.0 + lt + 0.5 * lt * lt);
        worst = worst.max((est.perturbation[0] - expected).abs());
        if k == steps {
            // zero steady-state error on a constant disturbance
            assert!((est.perturbation[0] - psi0).abs() < 1e-6 * psi0);
            // velocity: Euler leaves the half-step lag Ψ0·dt/2, nothing more
            assert!((est.velocity[0] - psi0 * t).abs() < psi0 * dt);
        }
        spo.advance(&Vector1::new(0.0), dt);
    }
    // Euler at λ·dt = 0.002 is within 1 % of the continuous closed form.
    assert!(worst < 0.01 * psi0, "worst deviation {worst}");
}

/// A joint moving at 0.2 rad/s under a constant perturbation; the
/// samples stop for 50 ms (a host stall) and resume. Propagated over the
/// true 51 ms, the observer meets the next sample where the joint is and
/// `ψ̂` stays within 5 % of the perturbation (measured 2.2 %: Euler's
/// half-step velocity lag, carried over the gap); advanced by one nominal
/// period instead (the old clamped step), it lags the joint by the gap's
/// motion, and `ψ̂` is thrown off by 68 times the perturbation.
#[test]
fn a_gap_between_samples_is_predicted_over_not_read_as_a_perturbation() {
    let (dt, psi0, v0) = (1e-3, 2.0, 0.2);
    let g = SpoGains::<1>::from_pole(Vector1::new(60.0), Vector1::new(0.0175), dt).unwrap();
    let x = |t: f64| v0 * t + 0.5 * psi0 * t * t;
    let run = |true_gap: bool| {
        let mut spo = Spo::new(g);
        let mut t = 0.0;
        // the observer starts at rest on a moving joint: let it converge
        for _ in 0..2000 {
            spo.observe(&Vector1::new(x(t)));
            spo.advance(&Vector1::new(0.0), dt);
            t += dt;
        }
        spo.observe(&Vector1::new(x(t)));
        let gap = 0.051;
        if true_gap {
            spo.propagate(&Vector1::new(0.0), gap);
        } else {
            spo.propagate(&Vector1::new(0.0), dt);
        }
        t += gap;
        let mut worst: f64 = 0.0;
        for _ in 0..200 {
            let e = spo.observe(&Vector1::new(x(t)));
            worst = worst.max((e.perturbation[0] - psi0).abs());
            spo.propagate(&Vector1::new(0.0), dt);
            t += dt;
        }
        worst
    };
    let (predicted, clamped) = (run(true), run(false));
    println!("worst ψ̂ error after the gap: predicted {predicted}, clamped {clamped} (ψ {psi0})");
    assert!(
        predicted < 0.05 * psi0,
        "predicted over the gap: {predicted}"
    );
    assert!(clamped > psi0, "one nominal period: {clamped}");
}

/// `ψ̂` does not jump at a retune from 20 to 60 rad/s, and converges.
#[test]
fn a_retune_keeps_the_estimate_and_converges_on_the_new_pole() {
    let (dt, psi0) = (1e-4, 3.0);
    let eps = Vector1::new(1.0);
    let slow = SpoGains::<1>::from_pole(Vector1::new(20.0), eps, dt).unwrap();
    let fast = SpoGains::<1>::from_pole(Vector1::new(60.0), eps, dt).unwrap();
    let mut spo = Spo::new(slow);
    let mut t = 0.0;
    let mut step = |spo: &mut Spo<1>| {
        let e = spo.observe(&Vector1::new(0.5 * psi0 * t * t));
        spo.advance(&Vector1::new(0.0), dt);
        t += dt;
        e.perturbation[0]
    };
    for _ in 0..1000 {
        step(&mut spo);
    }
    let before = spo.perturbation()[0];
    spo.retune(fast);
    assert!((spo.perturbation()[0] - before).abs() < 1e-12);
    assert_eq!(spo.gains(), &fast);
    assert!(
        (before - psi0).abs() > 0.1 * psi0,
        "not converged yet: {before}"
    );
    for _ in 0..3000 {
        step(&mut spo);
    }
    assert!((step(&mut spo) - psi0).abs() < 1e-3 * psi0);
}

#[test]
fn r_max_is_finite_and_positive() {
    let g = SpoGains::<1>::from_pole(Vector1::new(13.0), Vector1::new(1.0), 1e-3).unwrap();
    let r = g.r_max(0);
    assert!(r.is_finite() && r > 0.0 && r < 1.0, "{r}");
}
