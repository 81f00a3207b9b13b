//! Hand cases for each check of the supervisor.

use super::*;
use nalgebra::Vector1;

fn sup() -> RunawaySupervisor<1, 2> {
    RunawaySupervisor::new(RunawayLimits {
        following_error: Vector1::new(0.1),
        velocity: Vector1::new(1.0),
        pressure_min: 0.0,
        pressure_max: 20e6,
        pressure_rate: 1e9,
        stuck_time: 0.05,
        stuck_spool: 0.2,
        stuck_velocity: 0.02,
        stuck_identical_samples: 0,
        saturation_time: 0.1,
    })
}

#[test]
fn pressure_band_rate_and_stuck() {
    let mut s = sup();
    let dt = 1e-3;
    s.check_pressures(&[5e6, 3e6], &[0.0], &[0.0], dt).unwrap();
    // 0.5 MPa in 1 ms is 500 MPa/s: plausible
    s.check_pressures(&[5.5e6, 3e6], &[0.0], &[0.0], dt)
        .unwrap();
    // a dead transducer drops to 0 in one tick: 5500 MPa/s
    let e = s
        .check_pressures(&[0.0, 3e6], &[0.0], &[0.0], dt)
        .unwrap_err();
    assert!(matches!(e, Fault::PressureRate { chamber: 0, .. }), "{e}");
    assert!(e.to_string().contains("MPa/s"), "{e}");
    let e = s
        .check_pressures(&[-1.0, 3e6], &[0.0], &[0.0], dt)
        .unwrap_err();
    assert!(
        matches!(e, Fault::PressureOutOfRange { chamber: 0, .. }),
        "{e}"
    );
    // frozen with the valve closed is fine; with the valve open it is stuck
    let mut s = sup();
    for _ in 0..200 {
        s.check_pressures(&[5e6, 3e6], &[0.0], &[0.0], dt).unwrap();
    }
    let mut stuck = None;
    for i in 0..200 {
        if let Err(e) = s.check_pressures(&[5e6, 3e6], &[0.5], &[0.0], dt) {
            stuck = Some((i, e));
            break;
        }
    }
    let (i, e) = stuck.expect("stuck transducer not detected");
    assert!((49..=52).contains(&i), "after {i} ticks");
    assert!(matches!(e, Fault::PressureStuck { chamber: 0, .. }), "{e}");
    // valve shut, but the joint moves at 1 rad/s: the reading must change
    let mut s = sup();
    let mut stuck = None;
    for i in 0..200 {
        let q = f64::from(i) * 1e-3;
        if let Err(e) = s.check_pressures(&[5e6, 3e6], &[0.0], &[q], dt) {
            stuck = Some((i, e));
            break;
        }
    }
    let (i, e) = stuck.expect("stuck transducer on a moving joint not detected");
    assert!((49..=53).contains(&i), "after {i} ticks: {e}");
}

/// The "identical samples" rule: a reading repeated 30 times faults with the
/// valve shut and the joint still; a working transducer with one count of
/// noise on a steady pressure never repeats that long; a late tick counts
/// as one sample.
#[test]
fn a_reading_repeated_past_its_noise_is_stuck_still_or_not() {
    let mut s = sup();
    s.limits.stuck_identical_samples = 30;
    let dt = 1e-3;
    let mut stuck = None;
    for i in 0..100 {
        // one 51 ms tick among them: one sample, however long
        let h = if i == 5 { 0.051 } else { dt };
        if let Err(e) = s.check_pressures(&[5e6, 3e6], &[0.0], &[0.0], h) {
            stuck = Some((i, e));
            break;
        }
    }
    let (i, e) = stuck.expect("a reading repeated 30 times was not caught");
    assert_eq!(i, 30, "after {i} samples");
    assert!(matches!(e, Fault::PressureStuck { chamber: 0, .. }), "{e}");
    // one count (6.1 kPa) of Gaussian noise on a steady 5 MPa, quantised:
    // 10^5 samples, no fault (a repeat of 30 has probability ~1e-18)
    let mut s = sup();
    s.limits.stuck_identical_samples = 30;
    // xorshift64*: a uniform in (0, 1) without a dependency
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut uniform = move || {
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        ((state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    let count = 25e6 / 4095.0;
    let mut longest = 0;
    let mut run = 0;
    let mut last = 0.0;
    for _ in 0..100_000 {
        // Box-Muller from two uniforms: one count RMS
        let (u1, u2) = (uniform(), uniform());
        let n = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
        let v = ((5e6 + n * count) / count).round() * count;
        run = if v == last { run + 1 } else { 0 };
        longest = longest.max(run);
        last = v;
        s.check_pressures(&[v, v - 2e6], &[0.0], &[0.0], dt)
            .unwrap_or_else(|e| panic!("a working transducer faulted: {e}"));
    }
    assert!(longest < 15, "longest repeat {longest}");
}

#[test]
fn following_error_overspeed_and_saturation() {
    let mut s = sup();
    let z = Vector1::new(0.0);
    s.check_motion(&Vector1::new(0.05), &z, 1e-3).unwrap();
    // 0.5 rad/s measured over 10 ms: fine
    s.check_motion(&Vector1::new(0.055), &z, 1e-2).unwrap();
    assert!((s.velocity()[0] - 0.5).abs() < 1e-9);
    let e = s.check_motion(&Vector1::new(0.15), &z, 1.0).unwrap_err();
    assert!(e.to_string().contains("following error 8.59 deg"), "{e}");
    // -1.5 rad/s: 1.5 mrad back in 1 ms
    s.check_motion(&Vector1::new(0.0015), &z, 1.0).unwrap();
    let e = s.check_motion(&z, &z, 1e-3).unwrap_err();
    assert!(matches!(e, Fault::Overspeed { .. }), "{e}");
    let e = s
        .check_motion(&Vector1::new(f64::NAN), &z, 1.0)
        .unwrap_err();
    assert!(matches!(e, Fault::FollowingError { .. }), "{e}");
    let lim = Vector1::new(100.0);
    for _ in 0..95 {
        s.check_saturation(&Vector1::new(100.0), &lim, 1e-3)
            .unwrap();
    }
    let more = (0..10)
        .position(|_| {
            s.check_saturation(&Vector1::new(-100.0), &lim, 1e-3)
                .is_err()
        })
        .expect("saturation held past 100 ms not detected");
    assert!(more <= 6, "{more}");
    s.check_saturation(&Vector1::new(50.0), &lim, 1e-3).unwrap();
}

#[test]
fn remote_faults_name_the_variable() {
    let l = JointLimits::<1> {
        position_min: Vector1::new(-1.0),
        position_max: Vector1::new(1.0),
        velocity_max: Vector1::new(5.0),
        torque_max: Vector1::new(500.0),
    };
    let ok = Vector1::new(0.5);
    let e = l
        .check_leader(&ok, &Vector1::new(9.0), &Vector1::new(0.0))
        .unwrap_err();
    assert!(
        e.to_string().starts_with("invalid velocity 515.6620 deg/s"),
        "{e}"
    );
    let e = l
        .check_leader(&ok, &Vector1::new(0.0), &Vector1::new(f64::NAN))
        .unwrap_err();
    assert!(e.to_string().contains("operator torque NaN N·m"), "{e}");
    let e = l.check_reaction(&Vector1::new(-600.0)).unwrap_err();
    assert!(
        e.to_string().contains("reaction torque -600.0000 N·m"),
        "{e}"
    );
    assert!(l
        .check_leader(&Vector1::new(2.0), &ok, &ok)
        .unwrap_err()
        .to_string()
        .contains("position 114.5916 deg"));
}
