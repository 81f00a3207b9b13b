//! `POST /gains` on real `leader` and `follower` processes (issue 12,
//! `PROTOCOL.md` §10): a change during teleoperation ramps on both sides,
//! with no step in the leader's recorded torque; out-of-bounds values are
//! refused with the range; a change the follower's bounds refuse is
//! refused; the follower and a request without the token are refused.
//! Nothing here times anything: bounds are on values, waits are generous.

mod support;

use std::collections::BTreeMap;
use std::io::BufReader;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;
use support::*;

const LEADER: &str = env!("CARGO_BIN_EXE_leader");
const FOLLOWER: &str = env!("CARGO_BIN_EXE_follower");

fn spawn(bin: &str, dir: &Dir, name: &str, cfg: &str, record: Option<&Path>) -> Proc {
    let cfg_path = dir.0.join(format!("{name}.toml"));
    std::fs::write(&cfg_path, cfg).unwrap();
    let log = dir.0.join(format!("{name}.log"));
    let mut c = Command::new(bin);
    c.arg("--config")
        .arg(&cfg_path)
        .arg("--log-format")
        .arg("json");
    if let Some(r) = record {
        c.arg("--record").arg(r);
    }
    let child = c
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .expect("spawn daemon");
    Proc { child, log }
}

/// Per tick (log time, ns): the leader's torque command and the gains in use.
fn series(file: &Path) -> (BTreeMap<u64, [f64; 3]>, BTreeMap<u64, serde_json::Value>) {
    let f = std::fs::File::open(file).unwrap();
    let reader = mcap::io::MessageReader::new_with_options(
        BufReader::new(f),
        mcap::sans_io::LinearReaderOptions::default().with_skip_end_magic(true),
    );
    let (mut torque, mut gains) = (BTreeMap::new(), BTreeMap::new());
    for m in reader {
        let Ok(m) = m else { break };
        let v: serde_json::Value = match serde_json::from_slice(&m.data) {
            Ok(v) => v,
            Err(_) => continue,
        };
        match m.channel.topic.as_str() {
            "/leader/torque" => {
                let c = &v["command"];
                let t = [0, 1, 2].map(|j| c[j].as_f64().unwrap_or(f64::NAN));
                torque.insert(m.log_time, t);
            }
            "/leader/gains" => {
                gains.insert(m.log_time, v);
            }
            _ => {}
        }
    }
    (torque, gains)
}

fn k0(s: &serde_json::Value, which: &str) -> f64 {
    s["gains"][which]["force_gain"][0].as_f64().unwrap()
}

/// The log lines worth reading on a failure: warnings, errors, safety changes.
fn notable(p: &Proc) -> String {
    p.log_text()
        .lines()
        .filter(|l| {
            [
                "WARN",
                "ERROR",
                "\"amplifiers\"",
                "\"teleoperation\"",
                "\"gains\"",
            ]
            .iter()
            .any(|k| l.contains(k))
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The largest tick-to-tick change of any joint's torque over `ticks`.
fn largest_step(ticks: &[[f64; 3]]) -> f64 {
    ticks
        .windows(2)
        .map(|w| {
            (0..3)
                .map(|j| (w[1][j] - w[0][j]).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max)
}

#[test]
fn a_change_during_teleoperation_ramps_on_both_sides_without_a_torque_step() {
    let _g = serial();
    let (dir, net) = (Dir::new("gains"), Net::new());
    let keys = dir.keys();
    // Loose limits, as in tests/recording.rs: this test shows the gains, not
    // the real-time limits, on two shared cores.
    let cfg = config(&net, &keys, net.link, "script_rate = 1.0\n")
        .replace("watchdog_ms = 200.0", "watchdog_ms = 1000.0")
        .replace("max_stall_ms = 500.0", "max_stall_ms = 2000.0");
    let file = dir.0.join("leader.mcap");
    let leader = spawn(LEADER, &dir, "leader", &cfg, Some(&file));
    let follower = spawn(FOLLOWER, &dir, "follower", &cfg, None);
    // Before the session: refused, the follower must agree.
    assert!(wait_status(net.leader_op, 10.0, |s| s["gains"]["ramp_ms"] == 1000).is_some());
    start_teleoperation(&net);
    let before = status(net.leader_op).unwrap();
    assert_eq!(k0(&before, "current"), 0.02, "{}", before["gains"]);
    assert_eq!(before["gains"]["changes"], 0);
    // Teleoperate a while with the configured gains: the baseline.
    std::thread::sleep(Duration::from_millis(1500));
    let body = r#"{"force_gain": [0.005, 0.01, 0.005], "target_damping": [4.0, 70.0, 16.0]}"#;
    let (code, reply) = post_json(net.leader_op, "/gains", body);
    println!("POST /gains {body} → {code} {reply}");
    assert_eq!(code, 200, "{reply}\n{}", leader.log_text());
    // Mid-ramp: both sides show the change under way, toward the same target.
    let mid = wait_status(net.leader_op, 2.0, |s| s["gains"]["ramping"] == true);
    let l = status(net.leader_op).unwrap();
    println!("leader gains just after the request: {}", l["gains"]);
    assert!(mid.is_some() || l["gains"]["progress"] == 1.0);
    assert_eq!(k0(&l, "target"), 0.005, "{}", l["gains"]);
    // A second change while the first ramps is refused.
    let (code, reply) = post_json(
        net.leader_op,
        "/gains",
        r#"{"force_gain": [0.01, 0.01, 0.01]}"#,
    );
    if l["gains"]["ramping"] == true {
        assert_eq!(code, 409, "{reply}");
        assert!(reply.contains("in progress"), "{reply}");
    }
    // Both sides end at the target, teleoperation never interrupted.
    for op in [net.leader_op, net.follower_op] {
        assert!(
            wait_status(op, 10.0, |s| s["gains"]["progress"] == 1.0
                && s["gains"]["current"]["force_gain"][0] == 0.005)
            .is_some(),
            "{:?}\nleader log:\n{}\nfollower log:\n{}",
            status(op).map(|s| s["gains"].clone()),
            notable(&leader),
            notable(&follower)
        );
    }
    let (l, f) = (
        status(net.leader_op).unwrap(),
        status(net.follower_op).unwrap(),
    );
    println!("leader /status gains after the ramp: {}", l["gains"]);
    assert_eq!(
        l["gains"]["current"], f["gains"]["current"],
        "sides disagree"
    );
    assert_eq!(l["gains"]["current"]["target_damping"][1], 70.0);
    assert_eq!(
        (l["teleoperating"].as_bool(), f["teleoperating"].as_bool()),
        (Some(true), Some(true)),
        "leader fault {}, follower fault {}\nleader log:\n{}\nfollower log:\n{}",
        l["fault"],
        f["fault"],
        notable(&leader),
        notable(&follower)
    );
    assert!(l["gains"]["changes"].as_u64().unwrap() >= 1);
    // Out of bounds: refused with the range, nothing changed.
    let (code, reply) = post_json(
        net.leader_op,
        "/gains",
        r#"{"force_gain": [0.5, 0.01, 0.01]}"#,
    );
    println!("POST /gains force_gain [0.5, ..] → {code} {reply}");
    assert_eq!(code, 422, "{reply}");
    assert!(reply.contains("allowed 0.002 ..= 0.02"), "{reply}");
    assert!(reply.contains("leader.force_gain`[0] = 0.5"), "{reply}");
    let (code, reply) = post_json(net.leader_op, "/gains", r#"{"force_gain": [0.01, 0.01]}"#);
    assert_eq!(code, 422, "{reply}");
    // The follower does not take changes; nor does anyone without the token.
    let (code, reply) = post_json(
        net.follower_op,
        "/gains",
        r#"{"force_gain": [0.01, 0.01, 0.01]}"#,
    );
    assert_eq!(code, 409, "{reply}");
    assert!(reply.contains("on the leader"), "{reply}");
    let (code, reply) = post_json_auth(
        net.leader_op,
        "/gains",
        r#"{"force_gain": [0.01, 0.01, 0.01]}"#,
        None,
    );
    assert_eq!(code, 401, "{reply}");
    let (code, _) = post_json_auth(
        net.leader_op,
        "/gains",
        r#"{"force_gain": [0.01, 0.01, 0.01]}"#,
        Some("Bearer teleop-op-0000000000000000000000000000000000000000000000000000000000000000"),
    );
    assert_eq!(code, 401);
    assert_eq!(k0(&status(net.leader_op).unwrap(), "current"), 0.005);
    assert!(
        leader.wait_for_log("gain change 1 done", 2.0),
        "{}",
        leader.log_text()
    );
    assert!(
        follower.wait_for_log("gain change 1 ramping", 2.0),
        "{}",
        follower.log_text()
    );
    std::thread::sleep(Duration::from_millis(300));
    // Stop gracefully so the recording has its footer.
    assert_eq!(post(net.leader_op, "/stop").0, 200);
    let mut leader = leader;
    let _ = leader.child.wait();
    let (torque, gains) = series(&file);
    // The ramp as recorded: k_f moved through many values, never a step.
    let k: Vec<(u64, f64, f64)> = gains
        .iter()
        .map(|(&t, g)| {
            (
                t,
                g["force_gain"][0].as_f64().unwrap(),
                g["progress"].as_f64().unwrap(),
            )
        })
        .collect();
    let ramp: Vec<&(u64, f64, f64)> = k.iter().filter(|x| x.2 > 0.0 && x.2 < 1.0).collect();
    let largest_gain_step = k
        .windows(2)
        .map(|w| (w[1].1 - w[0].1).abs())
        .fold(0.0, f64::max);
    println!(
        "ramp: {} ticks with 0 < progress < 1; largest k_f step {largest_gain_step:.2e} of a 0.015 change",
        ramp.len()
    );
    assert!(ramp.len() > 200, "the ramp spans {} ticks", ramp.len());
    // 1 s at 1 kHz: 1.5e-5 a tick; a tick 50 ms late moves 0.00075.
    assert!(
        largest_gain_step < 0.015 * 0.1,
        "k_f stepped by {largest_gain_step}"
    );
    // The leader's torque: per-tick change over the ramp against the same
    // length of teleoperation just before it, in the same run.
    let (start, end) = (ramp[0].0, ramp[ramp.len() - 1].0);
    let span = end - start;
    let during: Vec<[f64; 3]> = torque.range(start..=end).map(|(_, t)| *t).collect();
    let baseline: Vec<[f64; 3]> = torque
        .range(start.saturating_sub(span)..start)
        .map(|(_, t)| *t)
        .collect();
    let (d, b) = (largest_step(&during), largest_step(&baseline));
    println!(
        "leader torque: largest tick-to-tick change {d:.4} N·m during the ramp ({} ticks), {b:.4} N·m before it ({} ticks)",
        during.len(),
        baseline.len()
    );
    assert!(baseline.len() > 200, "baseline of {} ticks", baseline.len());
    assert!(
        d <= 2.0 * b + 0.05,
        "a step in the leader's torque during the ramp: {d} N·m vs {b} N·m before"
    );
    drop(follower);
}

#[test]
fn a_change_the_follower_would_disagree_with_is_refused() {
    let _g = serial();
    let (dir, net) = (Dir::new("gains-refused"), Net::new());
    let keys = dir.keys();
    let cfg = config(&net, &keys, net.link, "script_rate = 1.0\n");
    // The follower's own bounds are narrower than the leader's.
    let narrow = format!("{cfg}\n[gains]\nmin_force_gain = [0.01, 0.002, 0.002]\n");
    let leader = spawn(LEADER, &dir, "leader", &cfg, None);
    let follower = spawn(FOLLOWER, &dir, "follower", &narrow, None);
    // No session yet: refused.
    assert!(wait_status(net.leader_op, 10.0, |s| s["gains"]["ramp_ms"] == 1000).is_some());
    let (code, reply) = post_json(
        net.leader_op,
        "/gains",
        r#"{"force_gain": [0.005, 0.02, 0.02]}"#,
    );
    if status(net.leader_op).unwrap()["link"] == "red" {
        assert_eq!(code, 409, "{reply}");
        assert!(reply.contains("link is not up"), "{reply}");
    }
    start_teleoperation(&net);
    // Within the leader's bounds, outside the follower's: the follower refuses.
    let (code, reply) = post_json(
        net.leader_op,
        "/gains",
        r#"{"force_gain": [0.005, 0.02, 0.02]}"#,
    );
    println!("POST /gains outside the follower's bounds → {code} {reply}");
    assert_eq!(code, 409, "{reply}\n{}", leader.log_text());
    assert!(reply.contains("the follower refused"), "{reply}");
    assert!(reply.contains("leader.force_gain`[0]"), "{reply}");
    // Neither side changed, and teleoperation goes on.
    for op in [net.leader_op, net.follower_op] {
        let s = status(op).unwrap();
        assert_eq!(k0(&s, "current"), 0.02, "{}", s["gains"]);
        assert_eq!(s["gains"]["changes"], 0, "{}", s["gains"]);
        assert_eq!(s["teleoperating"], true, "{s}");
    }
    assert!(
        follower.wait_for_log("outside the follower's bounds", 2.0),
        "{}",
        follower.log_text()
    );
    // Within both: accepted.
    let (code, reply) = post_json(
        net.leader_op,
        "/gains",
        r#"{"force_gain": [0.015, 0.02, 0.02]}"#,
    );
    assert_eq!(code, 200, "{reply}");
    for op in [net.leader_op, net.follower_op] {
        assert!(
            wait_status(op, 10.0, |s| s["gains"]["current"]["force_gain"][0]
                == 0.015)
            .is_some(),
            "{:?}",
            status(op).map(|s| s["gains"].clone())
        );
    }
}
