//! Attacks on the link's handshake, with the real daemons over loopback
//! sockets: refusals that look alike on the wire, a leader that is not the
//! pinned one, a man in the middle rewriting Hello, a recorded session
//! replayed into a new connection, and the downgrade rules of puzzle-only
//! mode. The leader's log is the only place that says which refusal it was.

mod support;

use std::io::{Read, Write};
use std::time::{Duration, Instant};
use support::*;
use teleop_protocol::keys::PrivateKey;
use teleop_protocol::message::{Message, NoiseBytes};
use teleop_protocol::{frame, CloseCode};

const LEADER: &str = env!("CARGO_BIN_EXE_leader");
const FOLLOWER: &str = env!("CARGO_BIN_EXE_follower");

fn wait_for_log(p: &Proc, what: &str, secs: f64) -> bool {
    let t = Instant::now();
    while t.elapsed().as_secs_f64() < secs {
        if p.log_text().contains(what) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    false
}

#[test]
fn unknown_identity_revoked_key_wrong_key_and_bad_puzzle_are_refused_alike() {
    let _g = serial();
    let (dir, net) = (Dir::new("refusals"), Net::new());
    let keys = dir.keys();
    let revoked = PrivateKey::from_bytes(rand::random());
    let extra = format!("revoked_keys = [\"{}\"]\n", revoked.public());
    let leader = Proc::spawn(
        LEADER,
        &dir,
        "leader",
        &config(&net, &keys, net.link, &extra),
    );
    assert!(wait_status(net.leader_op, 10.0, |_| true).is_some());
    let fresh = || PrivateKey::from_bytes(rand::random());
    let cases = [
        ("unknown identity", fresh(), "intruder", false),
        ("revoked key", revoked.clone(), "follower-1", false),
        ("wrong key", fresh(), "follower-1", false),
        ("bad puzzle", keys.follower_key(), "follower-1", true),
    ];
    let mut shapes = Vec::new();
    for (what, key, name, wrong_answer) in cases {
        let mut p = Peer::connect(net.link, peer_config(&keys, key, name));
        p.wrong_answer = wrong_answer;
        let ev = p.pump(3.0);
        let shape: Vec<usize> = frames(&p.wire).iter().map(Vec::len).collect();
        println!(
            "{what}: {:?}; frames from the leader (bytes) {shape:?}",
            closed(&ev)
        );
        assert_eq!(closed(&ev), Some(CloseCode::Refused), "{what}: {ev:?}");
        shapes.push(shape);
        assert_never_on(&net);
    }
    assert!(
        shapes.windows(2).all(|w| w[0] == w[1]),
        "the refusals differ on the wire: {shapes:?}"
    );
    // Only the leader's log says which.
    for says in [
        "unknown identity \\\"intruder\\\"",
        "revoked key",
        "which is not the key configured for it",
        "wrong bit-reversal answer",
    ] {
        assert!(
            wait_for_log(&leader, says, 3.0),
            "{says}: {}",
            leader.log_text()
        );
    }
    // and the real follower still gets in
    let mut p = Peer::connect(
        net.link,
        peer_config(&keys, keys.follower_key(), "follower-1"),
    );
    p.pump(2.0);
    assert!(p.conn.is_authorised(), "{}", leader.log_text());
}

#[test]
fn a_leader_that_is_not_the_pinned_one_is_refused_by_the_follower() {
    let _g = serial();
    let (dir, net) = (Dir::new("pinned"), Net::new());
    let keys = dir.keys();
    // The follower pins a key the leader does not hold.
    let other = PrivateKey::from_bytes(rand::random()).public();
    let cfg = config(&net, &keys, net.link, "")
        .replace(&keys.leader_public.to_string(), &other.to_string());
    let leader = Proc::spawn(LEADER, &dir, "leader", &config(&net, &keys, net.link, ""));
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    assert!(
        wait_for_log(&follower, "Noise handshake failed", 10.0),
        "{}",
        follower.log_text()
    );
    assert_eq!(status(net.follower_op).unwrap()["link"], "red");
    assert_never_on(&net);
    assert!(leader.log_text().contains("HandshakeFailed"));
    drop((leader, follower));

    // An impostor leader on the follower's address answers with a Noise
    // message it could not have made for the pinned key: the follower itself refuses.
    let (dir, net) = (Dir::new("impostor"), Net::new());
    let keys = dir.keys();
    let listener = std::net::TcpListener::bind(("127.0.0.1", net.link)).unwrap();
    let follower = Proc::spawn(
        FOLLOWER,
        &dir,
        "follower",
        &config(&net, &keys, net.link, ""),
    );
    let (mut s, _) = listener.accept().unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 512];
    let mut answered = 0;
    while let Ok(n) = s.read(&mut buf) {
        if n == 0 {
            break;
        }
        got.extend_from_slice(&buf[..n]);
        let f = frames(&got);
        if !f.is_empty() && answered == 0 {
            answered = 1;
            s.write_all(&frame::encode(&[0, 3, 0, 0])).unwrap(); // Hello{3, Leader, Keyed}
        }
        if f.len() >= 2 && answered == 1 {
            answered = 2;
            let mut b = [0u8; 128];
            let fake = Message::Handshake {
                noise: NoiseBytes(rand::random::<[u8; 32]>().repeat(2)[..48].to_vec()),
            };
            s.write_all(&frame::encode(fake.encode(&mut b).unwrap()))
                .unwrap();
        }
    }
    let last = frames(&got).last().map(|p| Message::decode(p).unwrap());
    assert_eq!(
        last,
        Some(Message::Close {
            code: CloseCode::HandshakeFailed
        }),
        "{}",
        follower.log_text()
    );
    assert!(
        wait_for_log(&follower, "by=\"us\"", 3.0) || follower.log_text().contains("\"by\":\"us\"")
    );
    assert_eq!(status(net.follower_op).unwrap()["link"], "red");
}

#[test]
fn a_man_in_the_middle_rewriting_hello_makes_the_handshake_fail() {
    let _g = serial();
    for (mode, code) in [
        (HELLO_VERSION, "VersionMismatch"),
        (HELLO_AUTH, "ConfigMismatch"),
        (HELLO_BYTES, "HandshakeFailed"),
    ] {
        let (dir, net) = (Dir::new(&format!("mitm{mode}")), Net::new());
        let keys = dir.keys();
        let proxy = Proxy::start_with(net.link, mode);
        let cfg = config(&net, &keys, proxy.port, "");
        let leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
        let follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
        let failed = wait_for_log(&leader, code, 10.0);
        std::thread::sleep(Duration::from_millis(300));
        println!("Hello rewritten (mode {mode}): leader closed with {code}");
        assert!(failed, "{code}: {}", leader.log_text());
        assert_eq!(status(net.follower_op).unwrap()["link"], "red");
        assert_never_on(&net);
        assert!(!leader.log_text().contains("session authorised"));
        drop((leader, follower));
    }
}

#[test]
fn a_captured_session_replayed_into_a_new_connection_is_refused() {
    let _g = serial();
    let (dir, net) = (Dir::new("replay-session"), Net::new());
    let keys = dir.keys();
    let proxy = Proxy::start(net.link);
    let cfg = config(&net, &keys, proxy.port, "");
    let leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let mut follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    assert!(wait_status(net.leader_op, 10.0, |s| s["link"] == "green").is_some());
    std::thread::sleep(Duration::from_millis(300));
    follower.kill9();
    assert!(wait_status(net.leader_op, 5.0, |s| s["link"] == "red").is_some());
    let recorded = proxy.recorded.lock().unwrap().clone();
    println!(
        "recorded {} bytes ({} frames) of the follower's session",
        recorded.len(),
        frames(&recorded).len()
    );
    // Replay everything the follower sent into a new connection.
    let mut s = std::net::TcpStream::connect(("127.0.0.1", net.link)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let _written_until_the_leader_closes = s.write_all(&recorded);
    let mut back = Vec::new();
    let _ = s.read_to_end(&mut back);
    assert!(
        wait_for_log(&leader, "handshake frame rejected", 5.0),
        "{}",
        leader.log_text()
    );
    assert_never_on(&net);
    assert_eq!(
        leader.log_text().matches("session authorised").count(),
        1,
        "only the real session was ever authorised"
    );
}

#[test]
fn puzzle_only_off_loopback_is_refused_at_start_without_the_flag() {
    let _g = serial();
    let (dir, net) = (Dir::new("puzzle-only"), Net::new());
    let keys = dir.keys();
    let base = config(&net, &keys, net.link, "")
        .replace("auth = \"keyed\"", "auth = \"puzzle-only\"")
        .replace(
            &format!("listen = \"127.0.0.1:{}\"", net.link),
            &format!("listen = \"0.0.0.0:{}\"", net.link),
        );
    let mut p = Proc::spawn(LEADER, &dir, "leader", &base);
    let st = p.child.wait().unwrap();
    let log = p.log_text();
    assert!(!st.success());
    assert!(log.contains("allow_unauthenticated"), "{log}");
    // With the flag it starts, warns, and says so in /status.
    let flagged = base.replace(
        "watchdog_ms = 200.0",
        "watchdog_ms = 200.0\nallow_unauthenticated = true",
    );
    let leader = Proc::spawn(LEADER, &dir, "leader2", &flagged);
    let s = wait_status(net.leader_op, 10.0, |s| !s["link_auth"].is_null())
        .and_then(|_| status(net.leader_op));
    let s = s.expect("leader with the flag did not start");
    assert_eq!(s["link_auth"]["mode"], "puzzle-only", "{s}");
    assert_eq!(s["link_auth"]["authenticated"], false);
    assert!(leader.log_text().contains("NOT authenticated"));
}
