//! MCAP recordings, read by an outside reader (the Python `mcap` package of
//! tests/requirements.txt, tests/recording/check_mcap.py): the demo's
//! recording opens and holds every channel of RECORDING.md with one tick per
//! period; `teleop report` on it prints the demo's own figures; daemons
//! killed with `kill -9` leave files readable up to their last flushed chunk.

mod support;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;
use support::*;

const TELEOP: &str = env!("CARGO_BIN_EXE_teleop");
const LEADER: &str = env!("CARGO_BIN_EXE_leader");
const FOLLOWER: &str = env!("CARGO_BIN_EXE_follower");

fn repo(p: &str) -> String {
    format!("{}/{p}", env!("CARGO_MANIFEST_DIR"))
}

/// Run the outside reader; returns what it found (panics with its reason).
fn check(file: &Path, extra: &[&str]) -> serde_json::Value {
    let out = Command::new("python3")
        .arg(repo("tests/recording/check_mcap.py"))
        .arg(file)
        .arg("--recording-md")
        .arg(repo("RECORDING.md"))
        .args(extra)
        .output()
        .expect("python3 (scripts/test installs tests/requirements.txt)");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(
        out.status.success(),
        "check_mcap.py {}: {stderr}\n{stdout}",
        file.display()
    );
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

fn teleop(args: &[&str]) -> std::process::Output {
    Command::new(TELEOP)
        .args(args)
        .output()
        .expect("run teleop")
}

#[test]
fn every_channel_is_documented() {
    let md = std::fs::read_to_string(repo("RECORDING.md")).unwrap();
    for c in teleop_runtime::record::CHANNELS {
        assert!(
            md.contains(&format!("| `/{{side}}/{}` |", c.name)),
            "RECORDING.md does not describe /{{side}}/{}",
            c.name
        );
    }
}

/// The demo's recording in the outside reader, and `teleop report` on it
/// against the demo's own report.
#[test]
fn demo_recording_opens_outside_and_reports_the_same() {
    // One pair of daemons (or one sim) at a time: several pairs of FIFO
    // loops at once in a debug build starve each other's network threads.
    let _g = serial();
    let dir = Dir::new("rec-demo");
    let file = dir.0.join("demo.mcap");
    // Loose limits as in tests/cli/commands.rs: this test shows the recording, not
    // the real-time limits, on two shared cores.
    let cfg = dir.0.join("demo.toml");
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
        "--record",
        file.to_str().unwrap(),
        "--json",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let demo: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    let found = check(&file, &["--simulated", "--min-seconds", "5"]);
    println!("outside reader: {found}");

    let out = teleop(&["report", file.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in ["report", "leader", "follower"] {
        assert_eq!(demo[key], report[key], "{key} differs");
    }
    assert!(
        demo["report"]["reaction_torque"]["peak_true_nm"]
            .as_f64()
            .unwrap()
            > 100.0
    );
    // and the text: the demo's table is the report's
    let text = teleop(&["report", file.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("reaction torque per joint"), "{text}");
    assert!(
        text.lines()
            .any(|l| l.starts_with("end_effector ") && l.contains('%')),
        "{text}"
    );
    assert!(text.contains("skipped: ticks left out"), "{text}");
}

/// `teleop sim --record` writes the same channels on the simulated clock,
/// and `teleop report` gives back the sim's figures.
#[test]
fn sim_recording_reports_the_sims_figures() {
    // Not beside the daemon tests: a debug-build sim takes a whole core.
    let _g = serial();
    let dir = Dir::new("rec-sim");
    let file = dir.0.join("sim.mcap");
    let out = teleop(&[
        "sim",
        "--scenario",
        "link2-free",
        "--json",
        "--record",
        file.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sim: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let found = check(&file, &["--simulated", "--lockstep"]);
    println!("outside reader: {found}");
    let out = teleop(&["report", file.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rep: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(sim["joints"], rep["report"]["joints"]);
    assert_eq!(sim["sim_seconds"], rep["report"]["sim_seconds"]);
}

fn spawn_recording(bin: &str, dir: &Dir, name: &str, cfg: &str, file: &Path) -> Proc {
    let cfg_path = dir.0.join(format!("{name}.toml"));
    std::fs::write(&cfg_path, cfg).unwrap();
    let log = dir.0.join(format!("{name}.log"));
    let child = Command::new(bin)
        .arg("--config")
        .arg(&cfg_path)
        .arg("--record")
        .arg(file)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .expect("spawn daemon");
    Proc { child, log }
}

fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// `kill -9` on both recording daemons in the middle of teleoperation: each
/// file opens in the outside reader (as a stream: it has no footer) and
/// holds the ticks up to at least 1 s before the kill; `teleop report` reads
/// the two together.
#[test]
fn kill_9_leaves_recordings_readable_to_the_last_chunk() {
    let _g = serial();
    let (dir, net) = (Dir::new("rec-kill"), Net::new());
    let keys = dir.keys();
    let cfg = config(&net, &keys, net.link, "script_rate = 2.0\n");
    let (lf, ff) = (dir.0.join("leader.mcap"), dir.0.join("follower.mcap"));
    let mut leader = spawn_recording(LEADER, &dir, "leader", &cfg, &lf);
    let mut follower = spawn_recording(FOLLOWER, &dir, "follower", &cfg, &ff);
    start_teleoperation(&net);
    std::thread::sleep(Duration::from_secs(3));
    let s = status(net.follower_op).unwrap();
    assert_eq!(s["teleoperating"], true, "{s}");
    assert_eq!(s["recording"]["dropped_records"], 0, "{s}");
    assert!(
        s["recording"]["file"]
            .as_str()
            .unwrap()
            .ends_with("follower.mcap"),
        "{s}"
    );
    let killed = unix_ns();
    leader.kill9();
    follower.kill9();
    for (file, side) in [(&lf, "leader"), (&ff, "follower")] {
        let found = check(file, &["--truncated", "--sides", side, "--simulated"]);
        println!("{side} after kill -9: {found}");
        let last = found[side]["last_ns"].as_u64().unwrap();
        assert!(
            last + 1_000_000_000 >= killed,
            "{side}: last tick {:.3} s before the kill",
            (killed - last) as f64 * 1e-9
        );
    }
    let out = teleop(&["report", lf.to_str().unwrap(), ff.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("read up to its last complete chunk"), "{err}");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("end_effector"), "{text}");
}
