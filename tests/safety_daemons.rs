//! The safety holes of the daemons, closed, shown with two real processes on
//! loopback: a configuration mismatch refused at the handshake with the key
//! and both values, and a one-second freeze of a whole daemon (`SIGSTOP`),
//! which its partner sees as a peer that stops reading and sending, and which
//! the frozen daemon itself faults on when it wakes. Times are printed and
//! asserted only against generous bounds.

mod support;

use std::process::Command;
use std::time::{Duration, Instant};
use support::*;

const LEADER: &str = env!("CARGO_BIN_EXE_leader");
const FOLLOWER: &str = env!("CARGO_BIN_EXE_follower");

#[test]
fn a_parameter_mismatch_is_refused_naming_the_key_and_both_values() {
    let _g = serial();
    let (dir, net) = (Dir::new("mismatch"), Net::new());
    let k = dir.keys();
    let leader_cfg = config(
        &net,
        &k,
        net.link,
        "[leader]\nforce_gain = [0.02, 0.03, 0.02]\n",
    );
    let follower_cfg = config(&net, &k, net.link, "");
    let leader = Proc::spawn(LEADER, &dir, "leader", &leader_cfg);
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &follower_cfg);
    let t = Instant::now();
    let seen = wait_status(net.follower_op, 10.0, |s| {
        s["fault"]["cause"]
            .as_str()
            .is_some_and(|c| c.contains("force_gain"))
    });
    let s = status(net.follower_op).unwrap();
    println!(
        "follower refused after {:.0} ms: {}",
        t.elapsed().as_secs_f64() * 1e3,
        s["fault"]["cause"]
    );
    assert!(seen.is_some(), "{s}\n{}", follower.log_text());
    let cause = s["fault"]["cause"].as_str().unwrap();
    assert!(
        cause.contains("`leader.force_gain`[1]")
            && cause.contains("0.02")
            && cause.contains("0.03"),
        "{cause}"
    );
    assert_eq!(s["link"], "red");
    let l = status(net.leader_op).unwrap();
    assert_eq!(l["link"], "red", "the leader never goes green either");
    assert!(
        leader.wait_for_log("force_gain", 5.0),
        "leader log: {}",
        leader.log_text()
    );
    assert_eq!(post(net.leader_op, "/switch-on").0, 409);
}

fn signal(p: &Proc, sig: &str) {
    let ok = Command::new("kill")
        .arg(sig)
        .arg(p.child.id().to_string())
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig}");
}

#[test]
fn a_one_second_freeze_powers_down_both_sides() {
    let _g = serial();
    let (dir, net) = (Dir::new("freeze"), Net::new());
    let k = dir.keys();
    let cfg = config(&net, &k, net.link, "");
    let _leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    start_teleoperation(&net);
    // The whole follower process freezes for 1 s: its control thread, its
    // network task (it stops reading and sending) and its simulated arm,
    // which moves on by the real time when it wakes.
    let t = Instant::now();
    signal(&follower, "-STOP");
    let leader_off = wait_status(net.leader_op, 5.0, |s| s["amplifiers"] == false);
    let leader_ms = t.elapsed().as_secs_f64() * 1e3;
    std::thread::sleep(Duration::from_secs(1).saturating_sub(t.elapsed()));
    signal(&follower, "-CONT");
    let follower_off = wait_status(net.follower_op, 5.0, |s| {
        s["amplifiers"] == false && s["holding"] == false
    });
    let l = status(net.leader_op).unwrap();
    let f = status(net.follower_op).unwrap();
    println!(
        "follower frozen 1 s: leader off after {leader_ms:.0} ms ({}); follower after waking: {}",
        l["fault"]["cause"], f["fault"]["cause"]
    );
    assert!(leader_off.is_some(), "leader stayed on: {l}");
    assert!(leader_ms < 2000.0, "watchdog 200 ms, got {leader_ms} ms");
    assert!(follower_off.is_some(), "follower stayed on: {f}");
    let cause = f["fault"]["cause"].as_str().unwrap_or("");
    assert!(
        cause.contains("stalled"),
        "the frozen side names its stall: {cause}"
    );
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(status(net.follower_op).unwrap()["amplifiers"], false);
}

/// An attacker on the follower's own address (loopback) that never stops:
/// a thread opens idle connections as fast as it can, keeping 32
/// open. (An attacker that also sends a Hello, a free step, is the limit
/// the README states: it competes with a slow follower's first round trip.)
struct Flood {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    /// Connections opened so far.
    opened: std::sync::Arc<std::sync::atomic::AtomicU64>,
    threads: Vec<std::thread::JoinHandle<u64>>,
}

impl Flood {
    fn start(port: u16) -> Flood {
        use std::sync::atomic::Ordering;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let opened = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let threads = (0..1)
            .map(|_| {
                let (stop, opened) = (stop.clone(), opened.clone());
                std::thread::spawn(move || {
                    let mut open = std::collections::VecDeque::new();
                    let mut n = 0u64;
                    while !stop.load(Ordering::SeqCst) {
                        if let Ok(s) = std::net::TcpStream::connect(("127.0.0.1", port)) {
                            open.push_back(s);
                            n += 1;
                            opened.fetch_add(1, Ordering::SeqCst);
                        }
                        if open.len() > 32 {
                            open.pop_front();
                        }
                    }
                    n
                })
            })
            .collect();
        Flood {
            stop,
            opened,
            threads,
        }
    }

    /// Wait (up to 10 s) until `n` connections have been opened.
    fn wait_opened(&self, n: u64) {
        let t = Instant::now();
        while self.opened.load(std::sync::atomic::Ordering::SeqCst) < n
            && t.elapsed() < Duration::from_secs(10)
        {
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn stop(self) -> u64 {
        self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
        self.threads.into_iter().map(|t| t.join().unwrap()).sum()
    }
}

#[test]
fn a_flood_of_connections_from_the_followers_own_address_cannot_keep_it_out() {
    let _g = serial();
    let (dir, net) = (Dir::new("lockout"), Net::new());
    let k = dir.keys();
    // the default limits: 16 pending, 8 per source
    let cfg = config(&net, &k, net.link, "");
    let leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    assert!(wait_status(net.leader_op, 10.0, |_| true).is_some());
    let flood = Flood::start(net.link);
    // 64 connections opened: far more than the leader's 8 slots for one
    // source (on a loaded host some never reach its accept queue).
    flood.wait_opened(64);
    // ... and wait until the leader has turned some away: only then is the
    // table under pressure when the honest follower connects (on an idle
    // host the flood's sockets can still be in the accept queue here).
    let pressed = wait_status(net.leader_op, 5.0, |s| {
        s["link_stats"]["refused_connections"].as_u64().unwrap_or(0) >= 8
    });
    assert!(pressed.is_some(), "the flood did not press within 5 s");
    // The honest follower, played by the test: its one connection must get
    // in (no retry), within the 1 s, while the flood goes on.
    let t = Instant::now();
    let mut p = Peer::connect(net.link, peer_config(&k, k.follower_key(), "follower-1"));
    // From the TCP connection on: a SYN the kernel dropped while the
    // accept queue was full (a CPU-starved host) costs its 1 s retransmission
    // before the leader can see the connection at all.
    let connected = t.elapsed();
    let t = Instant::now();
    let mut events = Vec::new();
    while !p.conn.is_authorised() && !p.conn.is_closed() && t.elapsed() < Duration::from_secs(5) {
        events.extend(p.pump(0.005));
    }
    let took = t.elapsed();
    let evicted = status(net.leader_op).unwrap()["link_stats"]["refused_connections"].clone();
    println!(
        "honest handshake done {:.0} ms after its TCP connection ({:.0} ms to connect), on its first connection, under the flood; leader evicted or refused {evicted} connections",
        took.as_secs_f64() * 1e3,
        connected.as_secs_f64() * 1e3
    );
    assert!(
        p.conn.is_authorised(),
        "evicted or refused: {events:?}\n{}",
        leader.log_text()
    );
    assert!(took < Duration::from_secs(1), "{took:?}");
    drop(p);
    // and the real follower daemon gets in too, the flood still running
    assert!(wait_status(net.leader_op, 5.0, |s| s["link"] == "red").is_some());
    let _follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    let green = wait_status(net.follower_op, 10.0, |s| s["link"] == "green");
    // the summary comes with the first connection a second after the last
    let summarised = leader.wait_for_log("a flood of unauthenticated connections", 5.0);
    let opened = flood.stop();
    println!("the attacker opened {opened} connections");
    assert!(green.is_some(), "follower kept out\n{}", leader.log_text());
    assert!(
        summarised,
        "the leader summarises the flood: {}",
        leader.log_text()
    );
}

#[test]
fn a_peer_that_stops_reading_is_closed_and_the_leader_powers_down() {
    let _g = serial();
    let (dir, net) = (Dir::new("noread"), Net::new());
    let k = dir.keys();
    // A watchdog longer than the test, so only the send queue can end it.
    let cfg =
        config(&net, &k, net.link, "").replace("watchdog_ms = 200.0", "watchdog_ms = 10000.0");
    let leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    assert!(wait_status(net.leader_op, 10.0, |_| true).is_some());
    let mut pc = peer_config(&k, k.follower_key(), "follower-1");
    pc.parameters.watchdog_ms = 10_000;
    let mut p = Peer::connect_small_buffer(net.link, pc);
    p.pump(0.5);
    assert!(p.conn.is_authorised(), "{}", leader.log_text());
    assert_eq!(post(net.leader_op, "/switch-on").0, 200);
    // From now on the peer only sends: its heartbeats keep the leader's
    // watchdog fed, while the leader's states pile up unread.
    let t = Instant::now();
    let sender = std::thread::spawn(move || p.send_only(20.0));
    let off = wait_status(net.leader_op, 20.0, |s| s["amplifiers"] == false);
    let took = t.elapsed();
    let s = status(net.leader_op).unwrap();
    println!(
        "peer stopped reading: leader off after {:.0} ms: {}",
        took.as_secs_f64() * 1e3,
        s["fault"]["cause"]
    );
    assert!(off.is_some(), "{s}");
    assert!(
        s["fault"]["cause"]
            .as_str()
            .unwrap_or("")
            .contains("stopped reading"),
        "{s}"
    );
    drop(sender);
}
