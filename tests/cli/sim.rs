//! `teleop sim`, `compare` and `--sweep` as a user runs them: the report,
//! its files and figures, and a run that faults.

use super::teleop;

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
