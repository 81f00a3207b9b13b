//! The other commands as a user runs them: bad input, the demo, the bench,
//! the report of a recording and the session parameters.

use super::teleop;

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
