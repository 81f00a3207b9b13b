//! Configuration files: every shipped file loads, bad input is refused with a message naming it.

use teleop::config::{ConfigError, SimConfig};
use teleop::scenario;
use teleop::sim::Setup;

#[test]
fn every_file_in_configs_loads_and_builds_every_scenario() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/configs");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let cfg = SimConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
        for sc in scenario::all() {
            Setup::new(&cfg, &sc, &path.display().to_string()).unwrap_or_else(|e| panic!("{e}"));
        }
        n += 1;
    }
    assert!(n >= 3, "only {n} config files found");
}

#[test]
fn shipped_sim_toml_is_the_default() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/sim.toml");
    let file = SimConfig::load(std::path::Path::new(path)).unwrap();
    let shown = toml::to_string(&SimConfig::default()).unwrap();
    assert_eq!(
        toml::to_string(&file).unwrap(),
        shown,
        "configs/sim.toml drifted from the defaults"
    );
    // --show-default-config output parses back to itself
    let reparsed = SimConfig::parse(&shown, "<shown>").unwrap();
    assert_eq!(toml::to_string(&reparsed).unwrap(), shown);
}

fn err(text: &str) -> String {
    let e = SimConfig::parse(text, "my.toml").expect_err("must be refused");
    let msg = e.to_string();
    assert!(msg.starts_with("my.toml"), "{msg}");
    msg
}

fn setup_err(text: &str) -> String {
    let cfg = SimConfig::parse(text, "my.toml").unwrap();
    let sc = scenario::find("ee-free").unwrap();
    match Setup::new(&cfg, &sc, "my.toml") {
        Err(e) => e.to_string(),
        Ok(_) => panic!("must be refused"),
    }
}

/// `follower.force_loop_bandwidth` is per valve; a configuration written
/// when it was one number still loads, with that number on both valves.
#[test]
fn force_loop_bandwidth_takes_one_number_or_one_per_valve() {
    let one = SimConfig::parse("[follower]\nforce_loop_bandwidth = 60.0\n", "<one>").unwrap();
    assert_eq!(one.follower.force_loop_bandwidth, [60.0, 60.0]);
    let int = SimConfig::parse("[follower]\nforce_loop_bandwidth = 80\n", "<int>").unwrap();
    assert_eq!(int.follower.force_loop_bandwidth, [80.0, 80.0]);
    let each = SimConfig::parse(
        "[follower]\nforce_loop_bandwidth = [90.0, 50.0]\n",
        "<each>",
    )
    .unwrap();
    assert_eq!(each.follower.force_loop_bandwidth, [90.0, 50.0]);
    let msg = err("[follower]\nforce_loop_bandwidth = [90.0, 50.0, 40.0]\n");
    assert!(
        msg.contains("force_loop_bandwidth") && msg.contains("link 2, end effector"),
        "{msg}"
    );
    let msg = err("[follower]\nforce_loop_bandwidth = [0.5, 60.0]\n");
    assert!(msg.contains("force_loop_bandwidth[0]"), "{msg}");
}

#[test]
fn unknown_keys_are_errors_naming_the_key() {
    let msg = err("[follower]\nbetta = [1.0, 1.0, 1.0]\n");
    assert!(msg.contains("betta"), "{msg}");
    let msg = err("[nonsense]\nx = 1\n");
    assert!(msg.contains("nonsense"), "{msg}");
}

/// Serde fills a three-joint array from the first three values and the
/// `toml` crate ignored the rest: a fourth value, of any type, was dropped
/// unseen. A longer array is refused naming its key, also inside an array
/// of tables; a short one was refused already.
#[test]
fn an_array_longer_than_its_key_takes_is_refused_naming_the_key() {
    let e = err("[follower]\nbeta = [10, 10, 10, \"x\"]\n");
    assert!(
        e.contains("my.toml")
            && e.contains("`follower.beta`")
            && e.contains("4 values given; it takes 3"),
        "{e}"
    );
    let e = err("[[nominal.cylinders]]\njoint_min_deg = -10.0\n[[nominal.cylinders]]\n[[nominal.cylinders]]\n");
    assert!(e.contains("nominal.cylinders"), "{e}");
    let e = err("[follower]\nbeta = [10, 10]\n");
    assert!(e.contains("length 2"), "{e}");
}

#[test]
fn out_of_range_values_name_key_value_and_range() {
    let e = SimConfig::parse("[follower]\nr = [0.7, 1.5, 0.7]\n", "my.toml").unwrap_err();
    match &e {
        ConfigError::OutOfRange {
            file,
            key,
            value,
            min,
            max,
        } => {
            assert_eq!(
                (file.as_str(), key.as_str(), *value, *min, *max),
                ("my.toml", "follower.r[1]", 1.5, 0.05, 0.99)
            );
        }
        other => panic!("{other:?}"),
    }
    let msg = e.to_string();
    assert!(
        msg.contains("follower.r[1]")
            && msg.contains("1.5")
            && msg.contains("0.05")
            && msg.contains("0.99"),
        "{msg}"
    );
    assert!(err("[run]\nperiod_ms = 0.0\n").contains("run.period_ms"));
    assert!(err("[environment]\nposition_deg = 170.0\n").contains("environment.position_deg"));
    assert!(err("[leader]\nforce_gain = [0.02, nan, 0.02]\n").contains("leader.force_gain[1]"));
}

#[test]
fn table1_literal_gains_are_refused_as_unstable() {
    let msg = setup_err("[follower.observer]\npreset = \"table1-literal\"\n");
    assert!(
        msg.contains("follower.observer") && msg.contains("joint 1") && msg.contains("unstable"),
        "{msg}"
    );
    assert!(msg.contains("alpha3^2 = 100"), "{msg}");
}

#[test]
fn explicit_unstable_gains_are_refused_and_stable_ones_accepted() {
    let unstable = "[leader.observer]\nk1 = [39.0, 39.0, 39.0]\nk2 = [507.0, 507.0, 507.0]\nalpha3 = [2.0, 7.0, 2.0]\neps0_deg = [57.29578, 57.29578, 57.29578]\n";
    let msg = setup_err(unstable);
    assert!(
        msg.contains("leader.observer") && msg.contains("joint 1") && msg.contains("Routh-Hurwitz"),
        "{msg}"
    );
    let stable = unstable.replace("7.0", "2.0");
    let cfg = SimConfig::parse(&stable, "my.toml").unwrap();
    assert!(Setup::new(&cfg, &scenario::find("ee-free").unwrap(), "my.toml").is_ok());
    assert!(
        err("[leader.observer]\nk1 = [1.0, 1.0, 1.0]\n").contains("need all of k1, k2 and alpha3")
    );
}

#[test]
fn poles_too_fast_for_the_period_and_thin_boundary_layers_are_refused() {
    let msg = setup_err(
        "[run]\nperiod_ms = 10.0\n[follower.observer]\nlambda_d = [300.0, 300.0, 300.0]\n",
    );
    assert!(
        msg.contains("forward-Euler") && msg.contains("Jury"),
        "{msg}"
    );
    let msg = setup_err("[follower]\nboundary_layer_deg_s = [60.0, 0.5, 60.0]\n");
    assert!(
        msg.contains("boundary_layer") && msg.contains("joint 1"),
        "{msg}"
    );
}

#[test]
fn meaningless_plant_parameters_are_refused() {
    let base =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/sim.toml")).unwrap();
    let bad = base.replacen("annulus_area = 0.00201539", "annulus_area = 0.004", 1);
    let msg = err(&bad);
    assert!(msg.contains("plant.cylinders[0].annulus_area"), "{msg}");
    // the nominal model is checked alike
    let bad = base.replacen(
        "annulus_area = 0.0020993692907613796",
        "annulus_area = 0.004",
        1,
    );
    let msg = err(&bad);
    assert!(msg.contains("nominal.cylinders[0].annulus_area"), "{msg}");
}

/// `teleop sim --out DIR` into a directory that cannot be made fails before
/// the simulation: the error names the path and no report is printed.
#[test]
fn sim_out_into_an_unwritable_directory_fails_before_the_run() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_teleop"))
        .args([
            "sim",
            "--scenario",
            "ee-contact",
            "--out",
            "/proc/teleop-out",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/proc/teleop-out"), "{err}");
    assert!(
        out.stdout.is_empty(),
        "the run went ahead: {}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn the_contact_schedule_of_the_6dof_slave_is_range_checked_naming_its_key() {
    let msg = err("[cartesian]\ncontact_boundary_layer_rad_s = 500.0\n");
    assert!(
        msg.contains("cartesian.contact_boundary_layer_rad_s"),
        "{msg}"
    );
    let msg = err("[cartesian]\ncontact_force_n = [8.0, 3.0]\n");
    assert!(msg.contains("cartesian.contact_force_n"), "{msg}");
    let msg = err("[cartesian]\ncontact_force_n = [-1.0, 3.0]\n");
    assert!(msg.contains("cartesian.contact_force_n"), "{msg}");
    let msg = err("[cartesian]\ncontact_filter_ms = -5.0\n");
    assert!(msg.contains("cartesian.contact_filter_ms"), "{msg}");
    let msg = err("[cartesian]\ncontact_release_mm_s = 1e9\n");
    assert!(msg.contains("cartesian.contact_release_mm_s"), "{msg}");
    let msg = err("[cartesian]\ncontact_estimation_pole_rad_s = 5000.0\n");
    assert!(
        msg.contains("cartesian.contact_estimation_pole_rad_s"),
        "{msg}"
    );
    SimConfig::parse(
        "[cartesian]\ncontact_boundary_layer_rad_s = 50.0\ncontact_force_n = [3.0, 8.0]\n",
        "ok.toml",
    )
    .unwrap();
}

#[test]
fn an_unknown_backend_or_hardware_transport_is_refused_naming_the_key() {
    let msg = err("[leader_daemon]\nbackend = \"ethercat\"\n");
    assert!(msg.contains("leader_daemon.backend"), "{msg}");
    let msg = err("[follower_daemon.hardware]\ntransport = \"udp\"\n");
    assert!(
        msg.contains("follower_daemon.hardware.transport") && msg.contains("\"shm\""),
        "{msg}"
    );
    let ok = SimConfig::parse(
        "[follower_daemon.hardware]\ntransport = \"shm\"\n",
        "my.toml",
    );
    assert!(ok.is_ok(), "{ok:?}");
}

/// `follower.friction_memory_deg` out of its range (0 ..= 5°), negative or
/// not a number, is refused naming the key; in range it is accepted.
#[test]
fn friction_memory_out_of_range_is_refused() {
    for bad in ["[0.0, -0.01, 0.0]", "[0.0, 6.0, 0.0]", "[0.0, nan, 0.0]"] {
        let msg = err(&format!("[follower]\nfriction_memory_deg = {bad}\n"));
        assert!(msg.contains("follower.friction_memory_deg"), "{msg}");
    }
    let cfg = SimConfig::parse(
        "[follower]\nfriction_memory_deg = [0.0, 0.005, 0.0]\n",
        "my.toml",
    )
    .unwrap();
    assert!(Setup::new(&cfg, &scenario::find("ee-free").unwrap(), "my.toml").is_ok());
}

#[test]
fn a_small_order_or_top_bit_public_key_is_refused_naming_the_key() {
    let zero = format!("x25519:{}", "00".repeat(32));
    let e = err(&format!(
        "[follower_daemon]\nleader_public_key = \"{zero}\"\n"
    ));
    assert!(
        e.contains("follower_daemon.leader_public_key") && e.contains("small order"),
        "{e}"
    );
    // A deny list may hold any key: nothing is refused for listing one.
    SimConfig::parse(
        &format!("[leader_daemon]\nrevoked_keys = [\"{zero}\"]\n"),
        "my.toml",
    )
    .unwrap();
    let top = format!("x25519:{}ff", "11".repeat(31));
    let e = err(&format!(
        "[leader_daemon.followers]\nfollower-1 = \"{top}\"\n"
    ));
    assert!(
        e.contains("leader_daemon.followers.follower-1") && e.contains("bit 255"),
        "{e}"
    );
}
