//! The laws of `control::scheme` closed around one-degree-of-freedom master
//! and slave masses, an operator's hand and a wall, with a constant delay
//! each way: the qualitative findings of 001 chapter 5 and §1.5 at the level
//! of the pure laws (the full arms come with `teleop compare`).
//!
//! * KFB reflects the sensed force and is stable on a compliant object but
//!   not on a stiff one (001 §1.5.3, §5.2);
//! * PEB is stable without delay and loses stability as the delay grows
//!   (§1.5.2);
//! * wave variables stay passive, hence bounded, at the same delay (§1.5.5).
//!
//! * over a lossy link (10 % random loss), wave integral transmission
//!   (eq 1.11) and communication signal management (eqs 1.12-1.16) keep the
//!   channel passive (§1.5.7). Plain waves held at their last value across a
//!   loss are not guaranteed passive (a held wave repeats energy already
//!   delivered); in this scenario they happened to stay passive too, so no
//!   test claims otherwise.
//!
//! * model-mediated teleoperation renders the follower's fitted contact
//!   model at the leader, so on the compliant object its force tracking at
//!   200 ms and 1 s of delay beats wave variables' (issue 9). On the stiff
//!   wall with delay it oscillates in this bench (the fitted surface moves
//!   with the slave's penetration); no test claims it is stable there.
//!
//! The link is [`teleop_sim::impairment`], the model `teleop sim` and
//! `teleop netem` use. All in simulated time; nothing here measures the host.

mod bench_1dof;

use bench_1dof::{describe, describe_lossy, run, run_lossy, Scheme};

#[test]
fn print_the_table() {
    // `cargo test -p teleop-sim --test schemes_1dof -- --nocapture` shows it.
    for s in [
        Scheme::Peb,
        Scheme::Kfb,
        Scheme::Wave,
        Scheme::WaveIntegral,
        Scheme::Csm,
        Scheme::ModelMediated,
    ] {
        for (wall, d) in [(500.0, 0), (5e4, 0), (500.0, 50), (5e4, 50), (5e4, 200)] {
            println!("{}", describe(s, wall, d));
        }
        println!("{}", describe_lossy(s, 5e4, 50, 0.1));
        for d in [200, 1000] {
            println!("{}", describe(s, 500.0, d));
        }
    }
}

const COMPLIANT: f64 = 500.0;
const STIFF: f64 = 5e4;

#[test]
fn kfb_is_stable_on_a_compliant_object_and_oscillates_on_a_stiff_one() {
    let soft = run(Scheme::Kfb, COMPLIANT, 0);
    assert!(
        soft.finite && soft.force_swing < 0.5,
        "{}",
        describe(Scheme::Kfb, COMPLIANT, 0)
    );
    let hard = run(Scheme::Kfb, STIFF, 0);
    assert!(
        hard.force_swing > 50.0,
        "{}",
        describe(Scheme::Kfb, STIFF, 0)
    );
    assert!(
        hard.energy_min < -1.0,
        "the force channel generates energy: {}",
        describe(Scheme::Kfb, STIFF, 0)
    );
}

#[test]
fn peb_loses_stability_as_the_delay_grows() {
    for d in [0, 50] {
        let o = run(Scheme::Peb, STIFF, d);
        assert!(
            o.finite && o.force_swing < 0.5,
            "{}",
            describe(Scheme::Peb, STIFF, d)
        );
    }
    let o = run(Scheme::Peb, STIFF, 200);
    assert!(o.force_swing > 5.0, "{}", describe(Scheme::Peb, STIFF, 200));
}

#[test]
fn wave_variables_stay_passive_and_bounded_under_delay() {
    for (wall, d) in [
        (COMPLIANT, 0),
        (STIFF, 0),
        (COMPLIANT, 50),
        (STIFF, 50),
        (STIFF, 200),
    ] {
        let o = run(Scheme::Wave, wall, d);
        assert!(
            o.finite && o.force_swing < 1.0,
            "{}",
            describe(Scheme::Wave, wall, d)
        );
        assert!(o.energy_min > -1e-9, "{}", describe(Scheme::Wave, wall, d));
    }
}

#[test]
fn the_split_observer_is_conservative() {
    // Each side checks E_in,remote(t − T) − E_out,local: wave variables keep
    // the whole channel passive at 200 ms, yet the split observer goes
    // negative, because energy the slave side itself stored (in its PI and
    // the wall) and got back is not credited to it. A passivity controller
    // driven by it damps more than passivity needs.
    let o = run(Scheme::Wave, STIFF, 200);
    assert!(
        o.energy_min > -1e-9 && o.lowest_observed < -0.01,
        "{}",
        describe(Scheme::Wave, STIFF, 200)
    );
}

#[test]
fn wave_integral_and_csm_stay_passive_with_ten_percent_loss() {
    for scheme in [Scheme::WaveIntegral, Scheme::Csm] {
        for wall in [COMPLIANT, STIFF] {
            let o = run_lossy(scheme, wall, 50, 0.1);
            let d = describe_lossy(scheme, wall, 50, 0.1);
            assert!(o.finite && o.max_slave < 0.4 && o.force_swing < 5.0, "{d}");
            assert!(o.energy_min > -1e-9, "{d}");
        }
    }
}

#[test]
fn model_mediated_tracks_force_better_than_waves_on_the_compliant_lid_under_long_delay() {
    for d in [200, 1000] {
        let mm = run(Scheme::ModelMediated, COMPLIANT, d);
        let wave = run(Scheme::Wave, COMPLIANT, d);
        let text = format!(
            "{}\n{}",
            describe(Scheme::ModelMediated, COMPLIANT, d),
            describe(Scheme::Wave, COMPLIANT, d)
        );
        assert!(
            mm.finite && mm.force_swing < 1.0 && mm.max_slave < 0.4,
            "{text}"
        );
        assert!(mm.force_rmse < wave.force_rmse, "{text}");
    }
}
