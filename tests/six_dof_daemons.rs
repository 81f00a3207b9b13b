//! 001's 6-DOF system through the two daemons, as two real processes on
//! loopback: the operator procedure runs as for the 3-DOF system, the
//! clutch engages at the operator's start-up release, the follower powers
//! down when the leader is killed, and a leader and follower of different
//! systems are refused at the handshake naming both. Times are bounded
//! generously, never asserted tight.

mod support;

use std::time::Instant;
use support::*;

const LEADER: &str = env!("CARGO_BIN_EXE_leader");
const FOLLOWER: &str = env!("CARGO_BIN_EXE_follower");

/// [`config`] for the 6-DOF system: `robot` and `device` set (top-level keys
/// come before the first table), the crs-writing scenario on both sides.
fn six(net: &Net, k: &Keys, robot: bool, device: bool) -> String {
    let mut top = String::new();
    if robot {
        top.push_str("robot = \"crs-a465\"\n");
    }
    if device {
        top.push_str("device = \"twin-pantograph\"\n");
    }
    // The datasheet model: no identification sweep at start on a loaded host.
    top.push_str("[cartesian]\nidentification = \"datasheet\"\n");
    // Each daemon plays a scenario of its own system.
    let pick = |six: bool| {
        let name = if six { "crs-writing" } else { "ee-free" };
        format!("scenario = \"{name}\"")
    };
    let base = config(net, k, net.link, "");
    let (l, f) = base.split_at(base.find("[follower_daemon]").unwrap());
    let at = "scenario = \"ee-free\"";
    top + &l.replace(at, &pick(device)) + &f.replace(at, &pick(robot))
}

#[test]
fn the_procedure_runs_the_clutch_engages_and_killing_the_leader_powers_the_follower_down() {
    let _g = serial();
    let (dir, net) = (Dir::new("six-dof"), Net::new());
    let k = dir.keys();
    let cfg = six(&net, &k, true, true);
    let mut leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    start_teleoperation(&net);
    // The script presses and releases the button 0.1-0.2 s after the start.
    let engaged = wait_status(net.follower_op, 10.0, |s| {
        s["joints"]["cartesian"]["engaged"] == true
    });
    let f = status(net.follower_op).unwrap();
    assert!(engaged.is_some(), "{f}\n{}", follower.log_text());
    // The follower decides the engagement; the leader shows what the
    // follower's newest state says, a link hop and a tick later.
    let shown = wait_status(net.leader_op, 5.0, |s| {
        s["joints"]["cartesian"]["engaged"] == true
    });
    let l = status(net.leader_op).unwrap();
    assert!(shown.is_some(), "{l}");
    assert_eq!(l["teleoperating"], true, "{l}");
    assert_eq!(f["amplifiers"], true);
    let t = Instant::now();
    leader.kill9();
    let off = wait_status(net.follower_op, 5.0, |s| {
        s["amplifiers"] == false && s["holding"] == false
    });
    let f = status(net.follower_op).unwrap();
    println!(
        "leader killed: follower powered down after {:.0} ms: {}",
        t.elapsed().as_secs_f64() * 1e3,
        f["fault"]["cause"]
    );
    assert!(off.is_some(), "{f}");
    assert!(f["fault"]["cause"].is_string(), "{f}");
    assert_eq!(f["teleoperating"], false);
    // Nothing moves again until the operator acts: still off later.
    std::thread::sleep(std::time::Duration::from_millis(500));
    assert_eq!(status(net.follower_op).unwrap()["amplifiers"], false);
}

#[test]
fn a_leader_and_follower_of_different_systems_are_refused_naming_both() {
    let _g = serial();
    let (dir, net) = (Dir::new("six-dof-mismatch"), Net::new());
    let k = dir.keys();
    let _leader = Proc::spawn(LEADER, &dir, "leader", &six(&net, &k, false, true));
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &six(&net, &k, false, false));
    let seen = wait_status(net.follower_op, 10.0, |s| {
        s["fault"]["cause"]
            .as_str()
            .is_some_and(|c| c.contains("robot / device"))
    });
    let s = status(net.follower_op).unwrap();
    assert!(seen.is_some(), "{s}\n{}", follower.log_text());
    let cause = s["fault"]["cause"].as_str().unwrap();
    assert!(
        cause.contains("hydraulic-3dof") && cause.contains("twin-pantograph"),
        "{cause}"
    );
    assert_eq!(s["link"], "red");
}
