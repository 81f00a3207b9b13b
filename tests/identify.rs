//! `teleop identify` (issue 6): the least-squares fit recovers the plant's
//! gravity products on a noise-free plant whose cylinders the model knows,
//! and on the default noisy plant it removes the free-space bias of `τ̂_e`.

use teleop::config::SimConfig;
use teleop::identify::{free_space_bias, identified_config, identify, GravityParams};
use teleop::scenario;

/// Noise-free sensors (no encoder noise, no pressure noise, quantisation or
/// lag) and the plant's own cylinders in `[nominal]`: the products come
/// back within 3 % (measured 0.2 % and 2.4 %) and the annulus areas within
/// 0.5 %. The plant keeps its real valves and seal stiction, which the fit
/// must see through.
#[test]
fn fit_recovers_the_plant_on_a_noise_free_plant() {
    let mut cfg = SimConfig::default();
    cfg.plant.encoder.noise_std = 0.0;
    cfg.plant.pressure_sensor.bits = 0;
    cfg.plant.pressure_sensor.noise_std = 0.0;
    cfg.plant.pressure_sensor.time_constant = 0.0;
    // noise-free transducers: the "30 identical samples" stuck rule does not hold
    cfg.follower.safety.stuck_identical_samples = 0;
    cfg.nominal.cylinders = cfg.plant.cylinders;
    let id = identify(&cfg).expect("identify");
    let truth = GravityParams::of(&cfg.plant.arm);
    assert!((id.plant.link2 - truth.link2).abs() < 1e-9);
    for (name, fit, t) in [
        ("P1", id.fitted.link2, truth.link2),
        ("P2", id.fitted.end_effector, truth.end_effector),
    ] {
        assert!(
            (fit / t - 1.0).abs() < 0.03,
            "{name}: fitted {fit}, plant {t}"
        );
    }
    for i in 0..2 {
        let (fit, t) = (id.annulus_area_m2[i], cfg.plant.cylinders[i].annulus_area);
        assert!((fit / t - 1.0).abs() < 0.005, "annulus {i}: {fit} vs {t}");
    }
    // Away from the datasheet's 47.5 / 8.75 kg·m: the fit moved.
    assert!((id.nominal.link2 / truth.link2 - 1.0).abs() > 0.15);
}

/// The default plant (noise on, the datasheet's areas in `[nominal]`): the
/// fitted model, with what `teleop identify` writes beside it, removes most
/// of the free-space `τ̂_e` before the wall in `ee-contact`. Measured: link
/// 2 −54.8 → 2.0 N·m mean, 60.4 → 18.2 N·m RMS (0.3 % and 2.8 % of its
/// 660 N·m contact peak; 23.3 N·m RMS before the friction memory), end
/// effector 65.3 → 0.7 N·m; held to a third of the bias before on both,
/// and on link 2 to 3 % of the peak, mean and RMS (issue 6).
#[test]
fn identified_model_removes_the_free_space_bias() {
    let cfg = SimConfig::default();
    let id = identify(&cfg).expect("identify");
    let after = identified_config(&cfg, &id);
    let sc = scenario::find("ee-contact").unwrap();
    let before = free_space_bias(&cfg, &sc).expect("before");
    let after = free_space_bias(&after, &sc).expect("after");
    for j in 1..3 {
        assert!(
            after.mean_nm[j].abs() < before.mean_nm[j].abs() / 3.0,
            "joint {j}: {before:?} -> {after:?}"
        );
    }
    assert!(
        after.mean_nm[1].abs() <= 0.03 * after.contact_peak_nm[1],
        "{after:?}"
    );
    assert!(
        after.rms_nm[1] <= 0.03 * after.contact_peak_nm[1],
        "{after:?}"
    );
}

/// `configs/identified.toml` is what `teleop identify` writes for the
/// default configuration (regenerate it with
/// `teleop identify --out configs/identified.toml` when the plant or the
/// follower's gains change).
#[test]
fn committed_identified_model_matches_the_command() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/identified.toml"
    ))
    .unwrap();
    let file = SimConfig::parse(&text, "configs/identified.toml").expect("loads");
    let id = identify(&SimConfig::default()).expect("identify");
    let committed = GravityParams::of(&file.nominal.arm);
    assert!((committed.link2 / id.fitted.link2 - 1.0).abs() < 0.01);
    assert!((committed.end_effector / id.fitted.end_effector - 1.0).abs() < 0.01);
    let expected = identified_config(&SimConfig::default(), &id).follower;
    assert_eq!(
        file.follower.estimation_lambda_d,
        expected.estimation_lambda_d
    );
    assert_eq!(
        file.follower.friction_memory_deg,
        expected.friction_memory_deg
    );
    assert_eq!(
        file.follower.boundary_layer_deg_s,
        expected.boundary_layer_deg_s
    );
    assert_eq!(file.follower.observer.lambda_d, expected.observer.lambda_d);
}

/// What `teleop identify` writes, loaded over a configuration, is what
/// `identified_config` gives for it, keys of other joints included: a
/// configuration's own base and end-effector observer poles and base and
/// link-2 boundary layers are kept, not reset to the defaults.
#[test]
fn the_written_file_loads_back_as_the_identified_configuration() {
    let mut cfg = SimConfig::default();
    cfg.follower.observer.lambda_d = [55.0, 60.0, 65.0];
    cfg.follower.boundary_layer_deg_s = [70.0, 80.0, 60.0];
    let id = identify(&SimConfig::default()).expect("identify");
    let expected = identified_config(&cfg, &id);
    assert_eq!(expected.follower.observer.lambda_d, [55.0, 50.0, 65.0]);
    assert_eq!(expected.follower.boundary_layer_deg_s, [70.0, 80.0, 40.0]);
    let text = teleop::identify::model_toml(&cfg, &id).expect("toml");
    let loaded = SimConfig::parse(&text, "<written>").expect("loads");
    assert_eq!(
        loaded.follower.observer.lambda_d,
        expected.follower.observer.lambda_d
    );
    assert_eq!(
        loaded.follower.boundary_layer_deg_s,
        expected.follower.boundary_layer_deg_s
    );
    assert_eq!(
        loaded.follower.estimation_lambda_d,
        expected.follower.estimation_lambda_d
    );
    assert_eq!(
        loaded.follower.friction_memory_deg,
        expected.follower.friction_memory_deg
    );
    assert_eq!(
        GravityParams::of(&loaded.nominal.arm),
        GravityParams::of(&expected.nominal.arm)
    );
}
