//! The `external` backend with real processes: a `follower` daemon on a
//! `teleop mock-driver` process (and a `leader` on `sim` where the link is
//! needed). A killed driver puts the daemon in its safe state with "driver
//! stalled"; a killed daemon makes the driver drop amplifier-enable; the
//! e-stop input latches and no network message clears it; a mirrored joint
//! with `direction = -1` moves the right way; a wrapped encoder is refused.
//! The two kill tests run over the shared-memory transport too.
//! Times are printed and asserted only against generous bounds (the
//! simulated-time test `runtime/tests/driver.rs` asserts the 2 periods).

mod support;

use std::process::{Command, Stdio};
use std::time::Instant;
use support::*;

const LEADER: &str = env!("CARGO_BIN_EXE_leader");
const FOLLOWER: &str = env!("CARGO_BIN_EXE_follower");
const TELEOP: &str = env!("CARGO_BIN_EXE_teleop");

/// Both daemons' configuration, the follower on `external` with its
/// driver's socket in `dir`, and `calibration` (TOML text) if given. A
/// driver process on this loaded 2-core host can miss 2 periods now and
/// then, so "driver stalled" takes 50 here (the 2 of the default are
/// asserted in simulated time, `runtime/tests/driver.rs`), as the link
/// watchdog and the stall limit are widened in `support::config`.
fn hw_config(dir: &Dir, net: &Net, k: &Keys, calibration: Option<&str>) -> String {
    hw_config_over(dir, net, k, calibration, "socket")
}

/// [`hw_config`] with the follower's `hardware.transport` (its
/// shared-memory file, for `"shm"`, in `dir`).
fn hw_config_over(
    dir: &Dir,
    net: &Net,
    k: &Keys,
    calibration: Option<&str>,
    transport: &str,
) -> String {
    let cal = calibration.map_or(String::new(), |text| {
        let p = dir.0.join("follower-cal.toml");
        std::fs::write(&p, text).unwrap();
        format!("calibration_file = \"{}\"\n", p.display())
    });
    // The daemon's stall limit is widened to 50 periods for this loaded
    // host; a driver frozen that long also repeats its last pressures, which
    // the stuck-transducer rule (30 identical samples) would name first. It
    // stays on, above the stall limit, so that these tests see the stall.
    config(
        net,
        k,
        net.link,
        "[follower.safety]\nstuck_identical_samples = 100\n",
    )
    .replace(
        "[follower_daemon]\n",
        "[follower_daemon]\nbackend = \"external\"\n",
    ) + &format!(
        "[follower_daemon.hardware]\ntransport = \"{transport}\"\nshm_file = \"{}\"\ndriver_socket = \"{}\"\nstall_periods = 50\n{cal}",
        dir.0.join("driver.shm").display(),
        dir.0.join("driver.sock").display()
    )
}

/// `teleop mock-driver --side follower` with `args`, its stderr in `driver.log`.
fn driver(dir: &Dir, cfg: &str, args: &[&str]) -> Proc {
    let cfg_path = dir.0.join("driver.toml");
    std::fs::write(&cfg_path, cfg).unwrap();
    let log = dir.0.join("driver.log");
    let child = Command::new(TELEOP)
        .args(["mock-driver", "--side", "follower", "--config"])
        .arg(&cfg_path)
        .args(args)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .expect("spawn mock-driver");
    let p = Proc { child, log };
    assert!(
        p.wait_for_log("mock-driver: follower plant", 30.0),
        "{}",
        p.log_text()
    );
    p
}

fn cause(port: u16) -> String {
    status(port).map_or(String::new(), |s| s["fault"]["cause"].to_string())
}

#[test]
fn a_killed_driver_puts_the_daemon_in_its_safe_state() {
    killed_driver("socket");
}

/// In shared memory nothing tells the daemon that the driver died: its
/// sequence number stops, and that is "driver stalled" too.
#[test]
fn a_killed_shared_memory_driver_puts_the_daemon_in_its_safe_state() {
    killed_driver("shm");
}

fn killed_driver(transport: &str) {
    let _g = serial();
    let (dir, net) = (Dir::new(&format!("hw-kill-driver-{transport}")), Net::new());
    let k = dir.keys();
    let cfg = hw_config_over(&dir, &net, &k, None, transport);
    let mut drv = driver(&dir, &cfg, &[]);
    let _leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    start_teleoperation(&net);
    let t = Instant::now();
    drv.kill9();
    let safe = wait_status(net.follower_op, 10.0, |s| s["amplifiers"] == false);
    println!(
        "follower safe {:.1} ms after the kill (as seen through /status): {}",
        t.elapsed().as_secs_f64() * 1e3,
        cause(net.follower_op)
    );
    assert!(safe.is_some(), "{}", follower.log_text());
    assert!(
        cause(net.follower_op).contains("driver stalled"),
        "{}",
        cause(net.follower_op)
    );
    let (code, body) = post(net.follower_op, "/switch-on");
    assert_eq!(code, 409, "{body}");
    assert!(body.contains("driver stalled"), "{body}");
}

#[test]
fn a_killed_daemon_makes_the_driver_drop_amplifier_enable() {
    killed_daemon("socket", false);
}

/// The same through a driver on its own clock (`--paced`): teleoperation
/// runs through it, and its watchdog is its own code path.
#[test]
fn a_killed_daemon_makes_a_paced_driver_drop_amplifier_enable() {
    killed_daemon("socket", true);
}

/// The same in shared memory: the daemon's sequence number stops, and the
/// driver (on its own clock) drops the line within its watchdog.
#[test]
fn a_killed_daemon_makes_a_shared_memory_driver_drop_amplifier_enable() {
    killed_daemon("shm", true);
}

fn killed_daemon(transport: &str, paced: bool) {
    let _g = serial();
    let (dir, net) = (
        Dir::new(&format!("hw-kill-daemon-{transport}-{paced}")),
        Net::new(),
    );
    let k = dir.keys();
    let cfg = hw_config_over(&dir, &net, &k, None, transport);
    let args: &[&str] = if paced {
        &["--watchdog-ms", "100", "--paced"]
    } else {
        &["--watchdog-ms", "100"]
    };
    let drv = driver(&dir, &cfg, args);
    let _leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let mut follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    start_teleoperation(&net);
    let before = drv.log_text().len();
    let t = Instant::now();
    follower.kill9();
    let dropped = drv.wait_for_log("amplifier-enable dropped", 10.0);
    let log = drv.log_text();
    let line = log[before..]
        .lines()
        .find(|l| l.contains("dropped"))
        .unwrap_or("");
    println!(
        "driver dropped the enable line {:.0} ms after the kill (seen through its log): {line}",
        t.elapsed().as_secs_f64() * 1e3
    );
    assert!(dropped, "{log}");
    assert!(
        line.contains("watchdog 100.0 ms"),
        "dropped after the kill: {log}"
    );
}

#[test]
fn the_estop_input_latches_and_no_network_message_clears_it() {
    let _g = serial();
    let (dir, net) = (Dir::new("hw-estop"), Net::new());
    let k = dir.keys();
    let cfg = hw_config(&dir, &net, &k, None);
    let estop = dir.0.join("estop");
    let _drv = driver(&dir, &cfg, &["--estop-file", estop.to_str().unwrap()]);
    let _leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let _follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    start_teleoperation(&net);
    std::fs::write(&estop, "").unwrap();
    assert!(wait_status(net.follower_op, 10.0, |s| s["amplifiers"] == false).is_some());
    assert!(
        cause(net.follower_op).contains("e-stop"),
        "{}",
        cause(net.follower_op)
    );
    // Neither the operator nor the leader can clear it while it is pressed.
    for _ in 0..3 {
        let (code, body) = post(net.follower_op, "/switch-on");
        assert_eq!(code, 409, "{body}");
        assert!(body.contains("e-stop"), "{body}");
        let _ = post(net.leader_op, "/switch-on");
        std::thread::sleep(std::time::Duration::from_millis(100));
        let s = status(net.follower_op).unwrap();
        assert_eq!(s["amplifiers"], false, "{s}");
    }
    // Released: still latched until the operator switches on again.
    std::fs::remove_file(&estop).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(300));
    let s = status(net.follower_op).unwrap();
    assert_eq!(s["amplifiers"], false, "{s}");
    assert!(s["fault"]["cause"].to_string().contains("e-stop"), "{s}");
    let (code, body) = post(net.follower_op, "/switch-on");
    assert_eq!(code, 200, "{body}");
}

/// The default calibration's three joints, joint 1 with `direction`.
fn calibration(direction: i8) -> String {
    let joint = |d: i8, limit: f64| {
        format!(
            "[[joint]]\ncounts_per_rev = 1048576.0\nzero_offset = 0\ndirection = {d}\nmin_deg = -200.0\nmax_deg = 200.0\ncommand_scale = 1.0\ncommand_limit = {limit}\n"
        )
    };
    joint(1, 1000.0) + &joint(direction, 1.0) + &joint(1, 1.0)
}

#[test]
fn a_mirrored_joint_with_direction_minus_one_moves_the_right_way() {
    let _g = serial();
    let (dir, net) = (Dir::new("hw-mirror"), Net::new());
    let k = dir.keys();
    let cfg = hw_config(&dir, &net, &k, Some(&calibration(-1)));
    let _drv = driver(&dir, &cfg, &["--mirror", "1"]);
    let _leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    start_teleoperation(&net);
    let (l0, f0) = (
        status(net.leader_op).unwrap(),
        status(net.follower_op).unwrap(),
    );
    println!(
        "at the start: leader {} deg, follower {} deg",
        l0["joints"]["positions_deg"], f0["joints"]["positions_deg"]
    );
    // Two seconds of the operator's script: the mirrored joint follows.
    let mut worst = 0.0f64;
    let t = Instant::now();
    while t.elapsed().as_secs_f64() < 2.0 {
        let s = status(net.follower_op).unwrap();
        assert_eq!(s["teleoperating"], true, "{s}\n{}", follower.log_text());
        worst = worst.max(
            s["joints"]["following_error_deg"][1]
                .as_f64()
                .unwrap()
                .abs(),
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let (l1, f1) = (
        status(net.leader_op).unwrap(),
        status(net.follower_op).unwrap(),
    );
    let moved = |a: &serde_json::Value, b: &serde_json::Value| {
        b["joints"]["positions_deg"][1].as_f64().unwrap()
            - a["joints"]["positions_deg"][1].as_f64().unwrap()
    };
    println!(
        "joint 1 moved: leader {:+.3} deg, follower {:+.3} deg; worst following error {worst:.3} deg",
        moved(&l0, &l1),
        moved(&f0, &f1)
    );
    assert!(worst < 2.0, "joint 1 following error {worst} deg");
    let start_error = f0["joints"]["positions_deg"][1].as_f64().unwrap()
        - l0["joints"]["positions_deg"][1].as_f64().unwrap();
    assert!(
        start_error.abs() < 1.0,
        "the mirrored joint reads the leader's sign: {start_error}"
    );
}

#[test]
fn a_joint_wrapped_at_power_up_is_refused() {
    let _g = serial();
    let (dir, net) = (Dir::new("hw-wrap"), Net::new());
    let k = dir.keys();
    let cfg = hw_config(&dir, &net, &k, None);
    let _drv = driver(&dir, &cfg, &["--wrap", "0"]);
    let _leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    let seen = wait_status(net.follower_op, 10.0, |s| {
        s["fault"]["cause"].to_string().contains("encoder wrapped")
    });
    assert!(
        seen.is_some(),
        "{}\n{}",
        cause(net.follower_op),
        follower.log_text()
    );
    assert_green(net.follower_op, &[&follower]);
    let (code, body) = post(net.follower_op, "/switch-on");
    println!("switch-on: {code} {body}");
    assert_eq!(code, 409, "{body}");
    assert!(
        body.contains("joint 0's encoder wrapped"),
        "{body}\n{}",
        follower.log_text()
    );
}

/// A second driver on a socket a running one is bound to is refused,
/// naming the socket; before, it took the socket over and the first was
/// cut off without a word.
#[test]
fn a_second_driver_on_a_live_socket_is_refused() {
    let _g = serial();
    let (dir, net) = (Dir::new("hw-busy"), Net::new());
    let k = dir.keys();
    let cfg = hw_config(&dir, &net, &k, None);
    let mut first = driver(&dir, &cfg, &[]);
    let out = Command::new(TELEOP)
        .args(["mock-driver", "--side", "follower", "--config"])
        .arg(dir.0.join("driver.toml"))
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("driver.sock") && err.contains("in use by a running driver"),
        "{err}"
    );
    assert!(
        first.child.try_wait().unwrap().is_none(),
        "the first driver stopped"
    );
    let _ = first.child.kill();
}
