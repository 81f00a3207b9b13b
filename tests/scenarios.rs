//! Section 6 of 000 reproduced in simulated time, asserted against what 000 reports.

mod common;

use teleop::scenario::PAPER;

#[test]
fn free_motion_tracking_beats_000_on_every_joint() {
    for name in ["ee-free", "link2-free", "base-free"] {
        let r = common::run(name, "");
        for (j, p) in r.joints.iter().zip(PAPER) {
            assert!(
                j.max_abs_error_deg < p.max_deg && j.mean_abs_error_deg < p.mean_deg,
                "{name} {}: max {:.4} (000: {}), mean {:.4} (000: {})",
                j.name,
                j.max_abs_error_deg,
                p.max_deg,
                j.mean_abs_error_deg,
                p.mean_deg
            );
        }
        assert!(r.beats_paper());
    }
}

/// The reaction-torque estimate over the contact phase is within 10 % RMSE of
/// the peak true torque, for the stiff and the compliant wall, and the contact
/// is substantial (the test would be empty against a wall it barely touches).
#[test]
fn contact_estimate_meets_its_target() {
    for cfg in [
        "",
        "[environment]\npreset = \"compliant\"\nposition_deg = 40.0\n",
    ] {
        let r = common::run("ee-contact", cfg);
        let rt = r
            .reaction_torque
            .expect("contact scenario reports reaction torque");
        assert_eq!(rt.joint, "end_effector");
        assert!(rt.peak_true_nm > 300.0, "peak {}", rt.peak_true_nm);
        assert!(rt.contact_end_s - rt.contact_start_s > 10.0);
        assert!(
            rt.relative_rmse <= 0.10,
            "RMSE {:.1} N·m = {:.1}% of peak",
            rt.rmse_nm,
            rt.relative_rmse * 100.0
        );
        // the operator feels the reflected torque
        assert!(rt.felt.relative_rmse <= 0.15, "felt {:?}", rt.felt);
        assert!(rt.felt.peak_felt_nm > 0.5 * rt.felt.peak_reflected_nm);
    }
}

/// ERRATA 8: eq 41 as printed adds minus the target acceleration. In the
/// contact scenario that sign makes tracking and the estimate clearly worse
/// than the corrected sign.
#[test]
fn eq41_as_printed_is_worse_than_the_corrected_sign() {
    let corrected = common::run("ee-contact", "");
    let printed = common::run("ee-contact", "[follower]\nfeedforward = \"as-printed\"\n");
    let (c, p) = (
        corrected.reaction_torque.unwrap(),
        printed.reaction_torque.unwrap(),
    );
    assert!(
        p.relative_rmse > 2.0 * c.relative_rmse,
        "printed {} vs corrected {}",
        p.relative_rmse,
        c.relative_rmse
    );
    assert!(printed.joints[1].max_abs_error_deg > 3.0 * corrected.joints[1].max_abs_error_deg);
}

#[test]
fn runs_are_deterministic_for_a_seed() {
    let noisy = "[plant]\npressure_noise_std = 20000.0\n[plant.encoder]\ncounts_per_rev = 131072\nnoise_std_deg = 0.002\n";
    let a = common::run("base-free", noisy);
    let b = common::run("base-free", noisy);
    let c = common::run("base-free", &format!("[run]\nseed = 7\n{noisy}"));
    let key = |r: &teleop::report::Report| {
        r.joints
            .iter()
            .map(|j| (j.max_abs_error_deg, j.mean_abs_error_deg))
            .collect::<Vec<_>>()
    };
    assert_eq!(key(&a), key(&b));
    assert_ne!(key(&a), key(&c));
}
