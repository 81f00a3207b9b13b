use super::*;
use nalgebra::{Matrix3, Rotation3, Vector1, Vector3};
use proptest::prelude::*;

#[test]
fn impedance_transform_is_eqs_4_4_and_4_5() {
    let b = 7.0f64;
    let t = WaveTransform::impedance(&Vector1::new(b)).unwrap();
    let (xdot, v) = (0.3, -1.2);
    let (f, u) = t.master(&Vector1::new(xdot), &Vector1::new(v));
    assert!((f[0] - (b * xdot + (2.0 * b).sqrt() * v)).abs() < 1e-12);
    assert!((u[0] - ((2.0 * b).sqrt() * xdot + v)).abs() < 1e-12);
    let (fs, vs) = (4.0, 0.7);
    let (xsd, us) = t.slave(&Vector1::new(fs), &Vector1::new(vs));
    assert!((xsd[0] - ((2.0 / b).sqrt() * vs - fs / b)).abs() < 1e-12);
    assert!((us[0] - ((2.0 / b).sqrt() * fs - vs)).abs() < 1e-12);
}

#[test]
fn master_decoding_inverts_the_encoding_exactly() {
    let t = WaveTransform::impedance(&Vector3::new(1.0, 30.0, 2000.0)).unwrap();
    let (f, xdot) = (Vector3::new(1.0, -2.0, 3.5), Vector3::new(0.2, 0.0, -0.7));
    let (u, v) = t.encode(&f, &xdot);
    let (f2, u2) = t.master(&xdot, &v);
    assert!((f2 - f).abs().max() < 1e-9 && (u2 - u).abs().max() < 1e-9);
}

#[test]
fn a_blocked_slave_is_felt_at_the_master_with_its_force() {
    // The master moves 1 cm in 0.1 s and stops; the slave is blocked
    // (ẋ_s = 0) and its PI on velocity (eq 4.3) winds up against the wall.
    // Once the waves settle, the master renders the force holding the slave.
    let dt = 1e-3;
    let t = WaveTransform::impedance(&Vector1::new(100.0)).unwrap();
    let mut m = WaveMaster::new(t, Vector1::repeat(f64::INFINITY));
    let mut s = WaveSlave::new(t, Vector1::repeat(f64::INFINITY));
    let (ki, kp) = (3000.0, 30.0);
    let mut integral = 0.0;
    let (mut um, mut us) = (Vector1::zeros(), Vector1::zeros());
    let (mut fmd, mut fs) = (Vector1::zeros(), Vector1::zeros());
    for k in 0..5000 {
        let xdot = if k < 100 { 0.1 } else { 0.0 };
        let mo = m.step(&Vector1::new(xdot), &us, dt);
        // PI on ẋ_sd − ẋ_s with ẋ_s = 0 (blocked), solved with the transform.
        let gain = Vector1::new(kp + ki * dt);
        let so = s.step_affine(&gain, &Vector1::new(ki * integral), &um, dt);
        (fmd, fs, um, us) = (mo.force, so.force, mo.wave, so.wave);
        integral += so.velocity[0] * dt;
    }
    assert!(fs[0] > 1.0, "the slave pushes on the wall: {fs}");
    assert!(
        (fmd[0] - fs[0]).abs() < 1e-3 * fs[0],
        "felt {fmd} vs applied {fs}"
    );
}

#[test]
fn bad_matrices_are_refused_by_name() {
    let err = |r: Result<WaveTransform<3>, ControlError>| match r {
        Err(ControlError::OutOfRange { name, .. }) => name,
        other => panic!("{other:?}"),
    };
    let i = Matrix3::identity();
    assert_eq!(
        err(WaveTransform::matrix(Matrix3::zeros(), Matrix3::zeros(), i)),
        "wave matrix A (singular)"
    );
    assert_eq!(
        err(WaveTransform::matrix(i, i, i)),
        "wave matrix S: |S + Sᵀ|"
    );
    assert_eq!(
        err(WaveTransform::matrix(i, Matrix3::zeros(), 2.0 * i)),
        "wave matrix Q: |QᵀQ − I|"
    );
    assert_eq!(
        err(WaveTransform::impedance(&Vector3::new(1.0, 0.0, 1.0))),
        "wave impedance b"
    );
}

fn family(a: [f64; 9], s: [f64; 3], angles: [f64; 3]) -> WaveTransform<3> {
    let a = Matrix3::from_row_slice(&a) + 3.0 * Matrix3::identity();
    let s = Matrix3::new(0.0, s[0], s[1], -s[0], 0.0, s[2], -s[1], -s[2], 0.0);
    let q = *Rotation3::from_euler_angles(angles[0], angles[1], angles[2]).matrix();
    WaveTransform::matrix(a, s, q).unwrap()
}

/// One wave channel with a constant delay of `delay` ticks, driven by a
/// master velocity and a slave force sequence; returns the lowest energy
/// `Σ (F_md ẋ_m − F_s ẋ_sd) dt` it ever held (J).
fn lowest_energy<const N: usize>(
    t: WaveTransform<N>,
    cutoff: f64,
    delay: usize,
    inputs: &[(JointVector<N>, JointVector<N>)],
    ticks: usize,
) -> f64 {
    let dt = 1e-3;
    let mut m = WaveMaster::new(t, JointVector::repeat(cutoff));
    let mut s = WaveSlave::new(t, JointVector::repeat(cutoff));
    // Ring buffers of the waves in flight (index k holds what was sent at k).
    let mut to_slave = vec![JointVector::<N>::zeros(); ticks];
    let mut to_master = vec![JointVector::<N>::zeros(); ticks];
    let (mut energy, mut lowest) = (0.0f64, 0.0f64);
    for k in 0..ticks {
        let (xdot, fs) = inputs[(k / 50) % inputs.len()];
        let received = |buf: &[JointVector<N>]| {
            if k >= delay {
                buf[k - delay]
            } else {
                JointVector::zeros()
            }
        };
        let vm = received(&to_master);
        let vs = received(&to_slave);
        let mo = m.step(&xdot, &vm, dt);
        let so = s.step(&fs, &vs, dt);
        to_slave[k] = mo.wave;
        to_master[k] = so.wave;
        energy += (mo.force.dot(&xdot) - fs.dot(&so.velocity)) * dt;
        lowest = lowest.min(energy);
    }
    lowest
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// `½(uᵀu − vᵀv) = Fᵀẋ` for every member of the family (the module's
    /// reading of Table 1.3).
    #[test]
    fn matrix_family_preserves_power(
        a in proptest::array::uniform9(-1.0f64..1.0),
        s in proptest::array::uniform3(-2.0f64..2.0),
        angles in proptest::array::uniform3(-3.0f64..3.0),
        f in proptest::array::uniform3(-10.0f64..10.0),
        x in proptest::array::uniform3(-10.0f64..10.0),
    ) {
        let t = family(a, s, angles);
        let (f, x) = (Vector3::from(f), Vector3::from(x));
        let (u, v) = t.encode(&f, &x);
        let power = 0.5 * (u.dot(&u) - v.dot(&v));
        prop_assert!((power - f.dot(&x)).abs() < 1e-9 * (1.0 + f.norm() * x.norm()));
        // And the slave's decoding solves the mirrored encoding.
        let (xsd, us) = t.slave(&f, &u);
        let (u2, v2) = t.encode(&f, &xsd);
        prop_assert!((u2 - u).abs().max() < 1e-8 && (v2 - us).abs().max() < 1e-8);
    }

    /// Lossless or dissipative: for constant delays of 50, 200 and 1000 ms and
    /// random operator and environment inputs, with the filters of Table 4.4's
    /// kind on both outgoing waves, the channel never delivers more energy than
    /// it was given.
    #[test]
    fn filtered_wave_channel_stays_passive_under_delay(
        inputs in proptest::collection::vec(
            (proptest::array::uniform3(-1.0f64..1.0), proptest::array::uniform3(-20.0f64..20.0)),
            4..40,
        ),
        b in 0.5f64..100.0,
        cutoff in 1.0f64..200.0,
    ) {
        let inputs: Vec<_> = inputs.into_iter().map(|(x, f)| (Vector3::from(x), Vector3::from(f))).collect();
        let t = WaveTransform::impedance(&Vector3::repeat(b)).unwrap();
        for delay in [50usize, 200, 1000] {
            let lowest = lowest_energy(t, cutoff, delay, &inputs, delay + 1500);
            prop_assert!(lowest >= -1e-9, "delay {delay} ms: energy fell to {lowest} J");
        }
    }

    /// The same for the rotated n-DOF family, unfiltered.
    #[test]
    fn matrix_wave_channel_stays_passive_under_delay(
        a in proptest::array::uniform9(-1.0f64..1.0),
        s in proptest::array::uniform3(-2.0f64..2.0),
        angles in proptest::array::uniform3(-3.0f64..3.0),
        inputs in proptest::collection::vec(
            (proptest::array::uniform3(-1.0f64..1.0), proptest::array::uniform3(-20.0f64..20.0)),
            4..20,
        ),
    ) {
        let inputs: Vec<_> = inputs.into_iter().map(|(x, f)| (Vector3::from(x), Vector3::from(f))).collect();
        let lowest = lowest_energy(family(a, s, angles), f64::INFINITY, 50, &inputs, 600);
        prop_assert!(lowest >= -1e-9, "energy fell to {lowest} J");
    }
}

#[test]
fn an_unfiltered_direct_force_channel_is_not_passive_under_delay() {
    // Baseline for the tests above: the same inputs sent as raw velocity and
    // force (the PEB/KFB way, no waves) generate energy with 50 ms of delay,
    // so the energy test can tell the two apart.
    let dt = 1e-3;
    let delay = 50;
    let ticks = 2000;
    let mut energy: f64 = 0.0;
    let mut lowest: f64 = 0.0;
    let xdot = |k: usize| (k as f64 * dt * 2.0 * std::f64::consts::PI * 2.0).sin();
    for k in delay..ticks {
        // The slave follows the delayed master velocity exactly; the master
        // renders the delayed slave force of a spring-damper environment.
        let xs_dot = xdot(k - delay);
        let fs = 5.0 * xs_dot;
        let fmd = if k >= 2 * delay {
            5.0 * xdot(k - 2 * delay)
        } else {
            0.0
        };
        energy += (fmd * xdot(k) - fs * xs_dot) * dt;
        lowest = lowest.min(energy);
    }
    assert!(lowest < -0.1, "{lowest}");
}
