//! The `teleop` command as a user runs it.

use std::process::Command;

fn teleop(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_teleop"))
        .args(args)
        .output()
        .expect("run teleop")
}

#[test]
fn list_names_every_scenario_with_the_comparisons() {
    let out = teleop(&["sim", "--list"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let names = teleop_runtime::scenario::all()
        .into_iter()
        .chain(teleop_runtime::scenario::comparison())
        .map(|s| s.name)
        .chain(
            teleop_runtime::cartesian::scenario::all()
                .into_iter()
                .map(|s| s.name),
        );
    for name in names {
        assert!(text.contains(name), "{text}");
    }
}

#[test]
fn json_report_has_the_documented_fields() {
    let out = teleop(&["sim", "--scenario", "ee-contact", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["scenario"], "ee-contact");
    assert!((v["sim_seconds"].as_f64().unwrap() - 140.0).abs() < 1e-6);
    assert!(v["wall_seconds"].as_f64().unwrap() > 0.0);
    let joints = v["joints"].as_array().unwrap();
    let names: Vec<_> = joints.iter().map(|j| j["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["base", "link2", "end_effector"]);
    for j in joints {
        for k in [
            "max_abs_error_deg",
            "max_error_time_s",
            "mean_abs_error_deg",
            "peak_perturbation_leader",
            "peak_perturbation_follower",
        ] {
            assert!(j[k].as_f64().unwrap().is_finite(), "{k}");
        }
    }
    let rt = &v["reaction_torque"];
    assert_eq!(rt["joint"], "end_effector");
    for k in ["rmse_nm", "peak_true_nm", "relative_rmse"] {
        assert!(rt[k].as_f64().unwrap() > 0.0, "{k}");
    }
    // every joint with a share of the contact, each naming its joint; the
    // end effector's entry is `reaction_torque`
    let per_joint = v["reaction_torque_per_joint"].as_array().unwrap();
    let names: Vec<_> = per_joint
        .iter()
        .map(|t| t["joint"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["base", "link2", "end_effector"]);
    assert!(per_joint[1]["relative_rmse"].as_f64().unwrap() > 0.0);
    assert_eq!(&per_joint[2], rt);
}

#[test]
fn out_and_plot_write_csv_rows_per_tick_and_figures() {
    let dir = std::env::temp_dir().join(format!("teleop-cli-{}", std::process::id()));
    let out = teleop(&[
        "sim",
        "--scenario",
        "base-free",
        "--out",
        dir.to_str().unwrap(),
        "--plot",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("base-free.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<_> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 1 + 3 * 10);
    assert!(
        header.contains(&"end_effector_tau_e_true_nm")
            && header.contains(&"base_psi_follower_norm")
    );
    // 55 s at 1 kHz, both ends included
    assert_eq!(lines.clone().count(), 55_001);
    let last: Vec<f64> = lines
        .last()
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    assert_eq!(last.len(), header.len());
    assert!((last[0] - 55.0).abs() < 1e-9);
    for fig in [
        "tracking",
        "error",
        "perturbation",
        "normalised",
        "reaction",
    ] {
        let png = std::fs::read(dir.join(format!("base-free-{fig}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{fig}");
        assert!(png.len() > 10_000, "{fig} is suspiciously small");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_run_that_faults_still_writes_what_led_up_to_it() {
    let dir = std::env::temp_dir().join(format!("teleop-cli-fault-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // base-free turns the base at up to 57°/s: a 20°/s limit stops it early
    let cfg = dir.join("slow.toml");
    std::fs::write(
        &cfg,
        "[follower.safety]\nmax_velocity_deg_s = [20.0, 360.0, 360.0]\n",
    )
    .unwrap();
    let out = teleop(&[
        "sim",
        "--scenario",
        "base-free",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("follower station went to its safe state") && err.contains("joint 0 velocity"),
        "{err}"
    );
    let csv = std::fs::read_to_string(dir.join("base-free.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert!(rows.len() > 100, "{} rows", rows.len());
    let last: f64 = rows[rows.len() - 1]
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    // the series stops at the tick before the fault, long before the 55 s end
    assert!(last < 50.0, "last row at {last} s");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_input_is_a_clear_error_not_a_panic() {
    let out = teleop(&["sim", "--scenario", "moon-landing"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown scenario") && err.contains("ee-contact"),
        "{err}"
    );
    // every scenario `--scenario` takes is listed, the comparisons' and the
    // 6-DOF system's too
    for name in ["payload", "compare-stiff", "crs-writing-50ms"] {
        assert!(err.contains(name), "{err}");
    }
    assert!(!err.contains("panicked"));
    // identify offers only what it takes
    let out = teleop(&["identify", "--scenario", "ee-free"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("choose a contact scenario: ee-contact, ee-impact"),
        "{err}"
    );
    // compare: a negative value reaches the range check, a delay or an
    // environment listed twice and a run too short for a verdict are refused
    for (args, says) in [
        (
            &["--loss", "-0.1"][..],
            "--loss: -0.1 is outside 0 ..= 0.95",
        ),
        (
            &["--delays", "50,50"][..],
            "--delays: 50 ms is listed twice",
        ),
        (
            &["--environments", "free,free"][..],
            "--environments: free is listed twice",
        ),
        (&["--duration", "1e-9"][..], "too short a run for a verdict"),
    ] {
        let out = teleop(&[&["compare"][..], args].concat());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(says),
            "{args:?}: {err}"
        );
    }
    // netem names the option in its own units
    let out = teleop(&[
        "netem",
        "--listen",
        "127.0.0.1:1",
        "--forward",
        "127.0.0.1:2",
        "--delay-ms",
        "1e12",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("--delay-ms 1000000000000 is outside 0 ..= 60000"),
        "{err}"
    );

    let cfg = std::env::temp_dir().join(format!("teleop-bad-{}.toml", std::process::id()));
    std::fs::write(&cfg, "[follower.observer]\npreset = \"table1-literal\"\n").unwrap();
    let out = teleop(&[
        "sim",
        "--scenario",
        "ee-free",
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(cfg.to_str().unwrap()) && err.contains("unstable"),
        "{err}"
    );
    assert!(!err.contains("panicked"));
    std::fs::remove_file(&cfg).ok();
}

/// The demo's whole path (key, daemons, procedure, teleoperation, graceful
/// stop, report) on a short slice of ee-contact played fast.
#[test]
fn demo_walks_the_procedure_and_reports_the_contact() {
    // This test shows the demo's path, not the stall and speed limits (the
    // node and fault tests do): the other tests of this file run beside it on
    // two shared cores, and at normal priority a tick can start 100+ ms late,
    // after which the follower catches up faster than its default limit.
    let cfg = std::env::temp_dir().join(format!("teleop-demo-{}.toml", std::process::id()));
    std::fs::write(
        &cfg,
        "[realtime]\nmax_stall_ms = 2000.0\n[link]\nwatchdog_ms = 5000.0\n\
         [follower.safety]\nmax_velocity_deg_s = [720.0, 720.0, 720.0]\n",
    )
    .unwrap();
    let out = teleop(&[
        "demo",
        "--config",
        cfg.to_str().unwrap(),
        "--script-start",
        "92",
        "--script-rate",
        "4",
        "--json",
    ]);
    std::fs::remove_file(&cfg).ok();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    for step in [
        "leader   SwitchOn   -> ok",
        "follower SwitchOn   -> ok",
        "leader   Read       -> ok",
        "follower Read       -> ok",
        "stopping gracefully",
        // the live line, every few seconds when stderr is not a terminal
        "| follower error",
        "report from",
    ] {
        assert!(err.contains(step), "missing {step:?} in\n{err}");
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rt = &v["report"]["reaction_torque"];
    assert!(rt["peak_true_nm"].as_f64().unwrap() > 300.0, "{rt}");
    // loose: the slice is played at 4x, much faster than the scenario (at 6x
    // the pull-back reaches 120 deg/s and the over-speed check rightly trips)
    // (measured 13.0 % in two runs after issue 6's contact-estimate work, the
    // observer on the measured actuator torque and the leader's contact
    // damping: absolute RMSE 79 N·m, peak 612; 40 % before)
    assert!(rt["relative_rmse"].as_f64().unwrap() < 0.2, "{rt}");
    assert!(v["leader"]["link_stats"]["rtt"]["count"].as_u64().unwrap() > 1000);
    assert_eq!(v["leader"]["link_stats"]["rejected"], 0);
    assert!(
        v["follower"]["control_loop"]["period"]["count"]
            .as_u64()
            .unwrap()
            > 5000
    );
}

/// `teleop bench` runs both phases and prints the documented JSON shape
/// (keys only: the numbers depend on the host).
#[test]
fn bench_prints_the_documented_json_shape() {
    let out = teleop(&["bench", "--seconds", "2", "--json"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    eprintln!("{err}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let keys = |v: &serde_json::Value| -> Vec<String> {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.sort();
        k
    };
    assert_eq!(
        keys(&v),
        [
            "crypto",
            "follower",
            "leader",
            "realtime",
            "reference",
            "seconds"
        ]
    );
    assert_eq!(v["seconds"], 2.0);
    assert!(["fifo", "other"].contains(&v["realtime"].as_str().unwrap()));
    for (side, stats) in [
        ("leader", &["lateness_us", "period_us", "rtt_us"][..]),
        ("follower", &["lateness_us", "period_us", "rtt_us"][..]),
        ("reference", &["lateness_us", "rtt_us"][..]),
    ] {
        let mut want: Vec<&str> = stats.to_vec();
        want.sort();
        assert_eq!(keys(&v[side]), want, "{side}");
        for s in stats {
            assert_eq!(
                keys(&v[side][s]),
                ["max", "p50", "p99", "p999"],
                "{side}.{s}"
            );
        }
    }
    println!("{}", String::from_utf8_lossy(&out.stdout));
}

#[test]
fn compare_prints_every_controller_and_estimator() {
    let out = teleop(&["sim", "--scenario", "link2-free", "--compare", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = v.as_array().unwrap();
    let names: Vec<_> = rows
        .iter()
        .map(|r| {
            format!(
                "{}/{}",
                r["controller"].as_str().unwrap(),
                r["estimator"].as_str().unwrap()
            )
        })
        .collect();
    assert_eq!(
        names,
        [
            "tsmcspo/spo",
            "tsmcspo/pressure",
            "smcspo/spo",
            "smcspo/pressure",
            "pd/spo",
            "pd/pressure"
        ]
    );
    let tsmc = &rows[0]["report"]["joints"][1]["max_abs_error_deg"];
    assert!(tsmc.as_f64().unwrap() < 0.5, "{tsmc}");
    let bad = teleop(&["sim", "--scenario", "ee-free", "--controller", "lqr"]);
    assert!(!bad.status.success());
    let e = String::from_utf8_lossy(&bad.stderr);
    assert!(
        e.contains("--controller") && e.contains("tsmcspo, smcspo, pd"),
        "{e}"
    );
}

#[test]
fn sweep_shards_merge_into_one_table() {
    let dir = std::env::temp_dir().join(format!("teleop-sweep-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut files = Vec::new();
    for k in ["1/2", "2/2"] {
        let out = teleop(&[
            "sim",
            "--sweep",
            "--corners",
            "--scenario",
            "base-free",
            "--shard",
            k,
            "--json",
            "--threads",
            "1",
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(String::from_utf8_lossy(&out.stderr).contains("[8/8]"));
        let f = dir.join(format!("shard{}.json", &k[..1]));
        std::fs::write(&f, &out.stdout).unwrap();
        files.push(f.display().to_string());
    }
    let out = teleop(&["sim", "--merge", &files[0], &files[1]]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("16 of 16 cells run (2 shard(s))")
            && text.contains("16 bounded, 0 fault, 0 diverged"),
        "{text}"
    );
    let twice = teleop(&["sim", "--merge", &files[0], &files[0]]);
    assert!(!twice.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Height (px) of a PNG, from its IHDR chunk.
fn png_height(png: &[u8]) -> u32 {
    u32::from_be_bytes([png[20], png[21], png[22], png[23]])
}

#[test]
fn plots_leave_out_joints_that_do_not_move() {
    let dir = std::env::temp_dir().join(format!("teleop-cli-still-{}", std::process::id()));
    let out = teleop(&[
        "sim",
        "--scenario",
        "ee-free",
        "--out",
        dir.to_str().unwrap(),
        "--plot",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // ee-free moves the end effector (and link 2 a little), never the base:
    // fewer than three 300-px panels.
    let png = std::fs::read(dir.join("ee-free-error.png")).unwrap();
    let h = png_height(&png);
    assert!(
        (300..900).contains(&h) && h.is_multiple_of(300),
        "height {h}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn demo_lists_the_scenarios_and_blames_its_own_options() {
    let out = teleop(&["demo", "--scenario", "nonexistent"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    for name in ["ee-free", "link2-free", "base-free", "ee-contact"] {
        assert!(err.contains(name), "{err}");
    }
    let out = teleop(&["demo", "--script-start", "500"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--script-start 500"), "{err}");
    assert!(!err.contains("leader_daemon"), "{err}");
    // the netem options, in their own units, negative values included
    for (args, says) in [
        (
            &["--loss-pct", "150"][..],
            "--loss-pct 150 is outside 0 ..= 95",
        ),
        (
            &["--jitter-ms", "-3"][..],
            "--jitter-ms -3 is outside 0 ..= 60000",
        ),
        (
            &["--burst", "0.5"][..],
            "--burst 0.5 is outside 1 ..= 1000000",
        ),
        (
            &["--system", "crs-a465", "--burst", "4"][..],
            "the netem options (--delay-ms, --jitter-ms, --loss-pct, --burst)",
        ),
    ] {
        let out = teleop(&[&["demo"][..], args].concat());
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

#[test]
fn report_of_a_missing_or_foreign_file_is_a_clear_error() {
    let out = teleop(&["report", "/nonexistent/x.mcap"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/nonexistent/x.mcap") && !err.contains("panicked"),
        "{err}"
    );
    let f = std::env::temp_dir().join(format!("teleop-not-mcap-{}.mcap", std::process::id()));
    std::fs::write(&f, "hello").unwrap();
    let out = teleop(&["report", f.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not a teleop MCAP recording"), "{err}");
    std::fs::remove_file(&f).ok();
}

/// `teleop params` prints what a side sends in its handshake (PROTOCOL.md
/// §3.5): the values of its configuration, their canonical encoding and
/// its digest, both as the handshake computes them; and a changed key
/// shows.
#[test]
fn params_prints_the_handshakes_parameters_and_digest() {
    use teleop_protocol::message::Role;
    let out = teleop(&["params", "--role", "follower", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cfg = teleop_runtime::config::SimConfig::default();
    let p = teleop_runtime::daemon::session_parameters(&cfg, Role::Follower);
    let hex = |b: &[u8]| b.iter().map(|x| format!("{x:02x}")).collect::<String>();
    assert_eq!(v["canonical_encoding"], hex(&p.canonical()));
    assert_eq!(v["digest_sha256"], hex(&p.digest()));
    assert!(hex(&p.canonical()).starts_with("e807"), "period 1000 µs");
    assert_eq!(v["parameters"]["force_gain"][1], cfg.leader.force_gain[1]);
    assert_eq!(v["state_limits"]["system_0"]["velocity_max_rad_s"], 5.0);
    let dir = std::env::temp_dir().join(format!("teleop-params-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("wave.toml");
    std::fs::write(&file, "scheme = \"wave\"\n[link]\ntransport = \"udp\"\n").unwrap();
    let out = teleop(&[
        "params",
        "--role",
        "leader",
        "--config",
        file.to_str().unwrap(),
    ]);
    let text = String::from_utf8(out.stdout).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(
        text.contains("4 (wave)") && text.contains("1 (udp)"),
        "{text}"
    );
    assert!(text.contains("schemes.wave.impedance"), "{text}");
}
