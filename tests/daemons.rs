//! The `leader` and `follower` executables over loopback: the procedure,
//! connection loss, a stalled link, hostile bytes, replay and forgery, a
//! second follower, and bad data on the wire (the attacks on the handshake
//! are in `tests/link_security.rs`). Timings are printed,
//! and asserted only against generous bounds.

mod support;

use std::time::{Duration, Instant};
use support::*;
use teleop_protocol::message::{FollowerState, Message};
use teleop_protocol::CloseCode;

const LEADER: &str = env!("CARGO_BIN_EXE_leader");
const FOLLOWER: &str = env!("CARGO_BIN_EXE_follower");

fn pair(dir: &Dir, net: &Net, connect: u16, extra: &str) -> (Proc, Proc, Keys) {
    let keys = dir.keys();
    let cfg = config(net, &keys, connect, extra);
    let leader = Proc::spawn(LEADER, dir, "leader", &cfg);
    let follower = Proc::spawn(FOLLOWER, dir, "follower", &cfg);
    (leader, follower, keys)
}

fn deg(v: &serde_json::Value, j: usize) -> f64 {
    v["joints"]["positions_deg"][j].as_f64().unwrap()
}

#[test]
fn two_processes_handshake_teleoperate_and_track() {
    let _g = serial();
    let (dir, net) = (Dir::new("track"), Net::new());
    let (leader, follower, _) = pair(&dir, &net, net.link, "script_rate = 4.0\n");
    // amplifiers are down until the operator acts
    assert!(
        wait_status(net.leader_op, 10.0, |s| s["link"] == "green").is_some(),
        "{}",
        leader.log_text()
    );
    assert_eq!(status(net.leader_op).unwrap()["amplifiers"], false);
    assert_eq!(status(net.follower_op).unwrap()["amplifiers"], false);
    start_teleoperation(&net);
    let mut worst: f64 = 0.0;
    let mut moved: f64 = 0.0;
    for _ in 0..40 {
        std::thread::sleep(Duration::from_millis(200));
        let (l, f) = (
            status(net.leader_op).unwrap(),
            status(net.follower_op).unwrap(),
        );
        assert_eq!(
            (l["teleoperating"].as_bool(), f["teleoperating"].as_bool()),
            (Some(true), Some(true))
        );
        // The follower's own view: its encoders against the leader's latest state.
        let e = f["joints"]["following_error_deg"][2].as_f64().unwrap();
        worst = worst.max(e.abs());
        moved = moved.max(deg(&f, 2));
    }
    println!("end effector moved to {moved:.1} deg; worst |follower - leader| the follower reported: {worst:.4} deg");
    assert!(moved > 20.0, "the operator script did not run");
    // 000's 0.6865 deg is held deterministically by the lockstep scenario
    // tests; here, in real time on a shared 2-core host, a host stall lets the
    // leader run ahead before the follower catches up (0.9 deg seen under a
    // parallel test run), so the bound is generous: it still fails a follower
    // that does not track.
    assert!(
        worst < 3.0,
        "tracking {worst} deg: the follower does not track"
    );
    let l = status(net.leader_op).unwrap();
    println!("leader link stats: {}", l["link_stats"]);
    assert!(l["link_stats"]["rtt"]["count"].as_u64().unwrap() > 100);
    // graceful stop: the follower hears the shutdown notice and powers down
    assert_eq!(post(net.leader_op, "/stop").0, 200);
    assert!(
        wait_status(net.follower_op, 5.0, |s| s["amplifiers"] == false
            && s["link"] == "red")
        .is_some()
    );
    let fs = status(net.follower_op).unwrap();
    assert!(
        fs["fault"]["cause"].as_str().unwrap().contains("shut down"),
        "{fs}"
    );
    drop(follower);
    assert!(
        leader.log_text().contains("teleoperation"),
        "structured events logged"
    );
}

fn leader_alone(tag: &str) -> (Dir, Net, Proc, Keys) {
    let (dir, net) = (Dir::new(tag), Net::new());
    let key = dir.keys();
    let leader = Proc::spawn(LEADER, &dir, "leader", &config(&net, &key, net.link, ""));
    assert!(
        wait_status(net.leader_op, 10.0, |_| true).is_some(),
        "leader did not start"
    );
    (dir, net, leader, key)
}

#[test]
fn kill_9_of_either_side_powers_the_other_down() {
    let _g = serial();
    let (dir, net) = (Dir::new("kill"), Net::new());
    let (leader, mut follower, _) = pair(&dir, &net, net.link, "");
    start_teleoperation(&net);
    let t = Instant::now();
    follower.kill9();
    wait_status(net.leader_op, 5.0, |s| s["amplifiers"] == false)
        .expect("leader never powered down");
    println!("follower kill -9 -> leader amplifiers off observed {:.1} ms after the kill (includes /status polling)", t.elapsed().as_secs_f64() * 1e3);
    let s = status(net.leader_op).unwrap();
    println!("leader fault: {}", s["fault"]);
    assert!(s["fault"]["cause"].is_string());
    drop(leader);

    let (dir, net) = (Dir::new("kill2"), Net::new());
    let (mut leader, follower, _) = pair(&dir, &net, net.link, "");
    start_teleoperation(&net);
    let t = Instant::now();
    leader.kill9();
    wait_status(net.follower_op, 5.0, |s| s["amplifiers"] == false)
        .expect("follower never powered down");
    println!("leader kill -9 -> follower amplifiers off observed {:.1} ms after the kill (includes /status polling)", t.elapsed().as_secs_f64() * 1e3);
    let s = status(net.follower_op).unwrap();
    println!("follower fault: {}", s["fault"]);
    assert!(s["fault"]["cause"].is_string());
    // the follower keeps trying to reconnect and stays down
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(status(net.follower_op).unwrap()["amplifiers"], false);
    drop(follower);
}

#[test]
fn a_stalled_link_powers_both_sides_down_within_the_watchdog() {
    let _g = serial();
    let (dir, net) = (Dir::new("stall"), Net::new());
    let proxy = Proxy::start(net.link);
    let (_leader, _follower, _) = pair(&dir, &net, proxy.port, "");
    start_teleoperation(&net);
    let t = Instant::now();
    proxy.set(STALL);
    let both = (0..2)
        .map(|i| {
            let port = if i == 0 {
                net.leader_op
            } else {
                net.follower_op
            };
            wait_status(port, 5.0, |s| s["amplifiers"] == false).map(|_| t.elapsed())
        })
        .collect::<Vec<_>>();
    let (l, f) = (
        both[0].expect("leader stayed on"),
        both[1].expect("follower stayed on"),
    );
    println!(
        "proxy stalled: leader off after {:.1} ms, follower off after {:.1} ms (watchdog 200 ms)",
        l.as_secs_f64() * 1e3,
        f.as_secs_f64() * 1e3
    );
    // The side whose watchdog fires first closes; the other may see the close first.
    let causes: Vec<String> = [net.leader_op, net.follower_op]
        .iter()
        .map(|&p| {
            status(p).unwrap()["fault"]["cause"]
                .as_str()
                .unwrap_or("")
                .to_string()
        })
        .collect();
    println!(
        "causes recorded: leader {:?}, follower {:?}",
        causes[0], causes[1]
    );
    // The link watchdog and the control thread's own staleness watchdog have
    // the same period; either may fire first.
    assert!(
        causes
            .iter()
            .any(|c| c.contains("Watchdog") || c.contains("no state from the partner")),
        "{causes:?}"
    );
    // generous: watchdog 200 ms plus scheduling on a loaded host
    assert!(l < Duration::from_secs(2) && f < Duration::from_secs(2));
}

#[test]
fn hostile_bytes_are_dropped_and_a_correct_follower_is_still_served() {
    let _g = serial();
    let (_dir, net, leader, keys) = leader_alone("hostile");
    use std::io::{Read, Write};
    let attempts: Vec<(&str, Vec<u8>)> = vec![
        (
            "oversized length prefix",
            vec![0xff, 0xff, 0xff, 0x7f, 1, 2, 3],
        ),
        ("zero length", vec![0, 0, 0, 0]),
        ("malformed message", vec![3, 0, 0, 0, 0xee, 0xee, 0xee]),
        (
            "random bytes",
            (0..200u32)
                .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
                .collect(),
        ),
    ];
    for (what, bytes) in attempts {
        let mut s = std::net::TcpStream::connect(("127.0.0.1", net.link)).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(3))).unwrap();
        s.write_all(&bytes).unwrap();
        let mut rest = Vec::new();
        let _ = s.read_to_end(&mut rest); // the leader closes the connection
        println!(
            "{what}: connection closed by the leader ({} bytes back)",
            rest.len()
        );
    }
    // half-open: connects and says nothing; the handshake timeout (2 s) drops it
    let mut half = std::net::TcpStream::connect(("127.0.0.1", net.link)).unwrap();
    half.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let t = Instant::now();
    let mut rest = Vec::new();
    let _ = half.read_to_end(&mut rest);
    println!(
        "half-open connection dropped after {:.2} s",
        t.elapsed().as_secs_f64()
    );
    assert!(t.elapsed() < Duration::from_secs(5));
    let log = leader.log_text();
    assert!(!log.contains("panicked"), "{log}");
    assert!(
        log.contains("ProtocolViolation"),
        "each was closed with a protocol violation"
    );
    let mut p = Peer::connect(
        net.link,
        peer_config(&keys, keys.follower_key(), "follower-1"),
    );
    p.pump(2.0);
    assert!(
        p.conn.is_authorised(),
        "the leader no longer serves a correct follower"
    );
}

#[test]
fn replayed_and_forged_frames_are_rejected_on_the_live_link() {
    let _g = serial();
    let (dir, net) = (Dir::new("replay"), Net::new());
    let proxy = Proxy::start(net.link);
    let (_leader, _follower, _) = pair(&dir, &net, proxy.port, "");
    start_teleoperation(&net);
    let rejected = || {
        status(net.follower_op).unwrap()["link_stats"]["rejected"]
            .as_u64()
            .unwrap()
    };
    assert_eq!(rejected(), 0);
    proxy.set(REPLAY_ONE);
    assert!(
        wait_status(net.follower_op, 3.0, |s| s["link_stats"]["rejected"] == 1).is_some(),
        "replay not rejected"
    );
    // an isolated replay is counted, the session goes on
    std::thread::sleep(Duration::from_millis(200));
    let s = status(net.follower_op).unwrap();
    assert_eq!(s["teleoperating"], true, "{s}");
    // A frame altered in transit fails its tag and uses up the leader's
    // sequence number: the next frame is a gap, and TCP never loses frames,
    // so the follower closes (PROTOCOL.md §4) and powers down.
    proxy.set(CORRUPT_ONE);
    let closed = wait_status(net.follower_op, 3.0, |s| {
        s["amplifiers"] == false && s["link"] == "red"
    });
    let s = status(net.follower_op).unwrap();
    assert!(closed.is_some(), "an altered frame closes the link: {s}");
}

#[test]
fn a_second_follower_is_refused_without_disturbing_the_live_session() {
    let _g = serial();
    let (dir, net) = (Dir::new("second"), Net::new());
    let (leader, _follower, keys) = pair(&dir, &net, net.link, "");
    start_teleoperation(&net);
    let before = status(net.leader_op).unwrap()["link_stats"]["received"]
        .as_u64()
        .unwrap();
    let mut intruder = Peer::connect(
        net.link,
        peer_config(&keys, keys.follower_key(), "follower-1"),
    );
    let events = intruder.pump(3.0);
    assert_eq!(closed(&events), Some(CloseCode::Busy));
    // Busy in place of Authorised: the intruder never had a session, so it
    // sent no state towards the live one (PROTOCOL.md §3.7).
    assert!(
        !events
            .iter()
            .any(|e| matches!(e, teleop_protocol::session::Event::Authorised { .. })),
        "{events:?}"
    );
    std::thread::sleep(Duration::from_millis(300));
    let s = status(net.leader_op).unwrap();
    assert_eq!(s["teleoperating"], true, "{s}");
    assert!(
        s["link_stats"]["received"].as_u64().unwrap() > before + 100,
        "the live session stalled"
    );
    assert_eq!(s["link_stats"]["refused_connections"], 1);
    assert!(leader
        .log_text()
        .contains("authenticated follower refused: a session is live"));
}

#[test]
fn non_finite_and_out_of_range_values_on_the_wire_trip_the_safe_state() {
    let _g = serial();
    let (_dir, net, leader, keys) = leader_alone("inject");
    let mut p = Peer::connect(
        net.link,
        peer_config(&keys, keys.follower_key(), "follower-1"),
    );
    let ev = p.pump(1.0);
    assert!(
        p.conn.is_authorised(),
        "{:?} {}",
        closed(&ev),
        leader.log_text()
    );
    assert_eq!(post(net.leader_op, "/switch-on").0, 200);
    let good = FollowerState {
        time_us: 0,
        echo_delay_us: 0,
        echo_time_us: 0,
        positions: [0.0, 0.5, 0.0],
        perturbation: [0.0; 3],
        reaction_torque: [0.0; 3],
        amplifiers: true,
        read: false,
        scheme: teleop_protocol::SchemeData::default(),
    };
    // From now on the fake follower says its amplifiers are on, as a real
    // one would: a drop of that bit powers the leader down.
    p.heartbeat = Some(good);
    p.conn.send(&Message::FollowerState(good)).unwrap();
    p.pump(0.2);
    assert_eq!(status(net.leader_op).unwrap()["amplifiers"], true);
    // the sender-side check refuses it ...
    let mut bad = good;
    bad.reaction_torque[2] = f64::NAN;
    assert!(
        p.conn.send(&Message::FollowerState(bad)).is_err(),
        "a NaN must never be sent"
    );
    // ... so a faulty peer bypasses it
    for v in [f64::NAN, f64::INFINITY, 1e9] {
        bad.reaction_torque[2] = v;
        p.conn.send_unchecked(&Message::FollowerState(bad));
    }
    let events = p.pump(2.0);
    assert_eq!(closed(&events), Some(CloseCode::InvalidData));
    assert!(wait_status(net.leader_op, 3.0, |s| s["amplifiers"] == false).is_some());
    let s = status(net.leader_op).unwrap();
    assert!(
        s["fault"]["cause"]
            .as_str()
            .unwrap()
            .contains("InvalidData"),
        "{s}"
    );
    assert_eq!(s["link_stats"]["invalid"], 3);
}

#[test]
fn group_readable_key_files_are_refused_with_the_fix() {
    let _g = serial();
    let (dir, net) = (Dir::new("perm"), Net::new());
    let keys = dir.keys();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&keys.leader, std::fs::Permissions::from_mode(0o640)).unwrap();
    }
    let mut p = Proc::spawn(LEADER, &dir, "leader", &config(&net, &keys, net.link, ""));
    let status = p.child.wait().unwrap();
    assert!(!status.success());
    let log = p.log_text();
    assert!(log.contains("chmod 600"), "{log}");
}
