//! The worked examples of `PROTOCOL.md` are checked against the
//! implementation: the hex blocks are read out of the document itself. On a
//! wire change the failure prints the implementation's bytes, laid out as the
//! document's blocks, to paste in.

mod common;

use common::*;
use teleop_protocol::message::{AuthMode, Role};
use teleop_protocol::session::Connection;
use teleop_protocol::{auth, keys::PrivateKey, noise, Message};

/// Hex bytes of the code block that follows `<!-- example: NAME -->` in PROTOCOL.md.
fn example(name: &str) -> Vec<u8> {
    let doc = include_str!("../PROTOCOL.md");
    let marker = format!("<!-- example: {name} -->");
    let Some(at) = doc.find(&marker) else {
        return Vec::new();
    };
    let block = &doc[at + marker.len()..];
    let open = block.find("```").unwrap() + 3;
    let body = &block[open..];
    let body = &body[body.find('\n').unwrap() + 1..];
    let close = body.find("```").unwrap();
    body[..close]
        .split_whitespace()
        .map(|h| u8::from_str_radix(h, 16).unwrap_or_else(|_| panic!("bad hex {h:?}")))
        .collect()
}

fn hex(b: &[u8]) -> String {
    b.chunks(16)
        .map(|l| {
            l.iter()
                .map(|x| format!("{x:02x}"))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The handshake of `common::cfg` with the fixed keys and `transport`,
/// every frame of each side in the order sent; then one leader state (the
/// last frame of a TCP session; the only datagram of a UDP one).
fn transcript(transport: u8) -> (Vec<Vec<u8>>, Vec<Vec<u8>>) {
    let with = |role| {
        let mut c = cfg(role, AuthMode::Keyed);
        c.parameters.transport = transport;
        c
    };
    let mut l = Connection::server(with(Role::Leader), EL, PUZZLE, 0);
    let mut f = Connection::client(with(Role::Follower), EF, 0);
    let (mut from_l, mut from_f) = (Vec::new(), Vec::new());
    for _ in 0..10 {
        while let Some(b) = f.poll_transmit() {
            l.handle_bytes(&b, 0);
            from_f.push(b);
        }
        while let Some(b) = l.poll_transmit() {
            f.handle_bytes(&b, 0);
            from_l.push(b);
        }
    }
    assert!(l.is_authorised() && f.is_authorised());
    l.send(&Message::LeaderState(leader_state())).unwrap();
    from_l.push(l.poll_transmit().or_else(|| l.poll_datagram()).unwrap());
    (from_l, from_f)
}

/// The leader state of the last example.
fn leader_state() -> teleop_protocol::LeaderState {
    teleop_protocol::LeaderState {
        time_us: 1000,
        echo_time_us: 900,
        echo_delay_us: 40,
        positions: [0.5, 0.0, 0.25],
        velocities: [0.0; 3],
        operator_torque: [1.5, 0.0, 0.0],
        amplifiers: true,
        read: true,
        scheme: teleop_protocol::SchemeData {
            index: 5,
            wave: [0.25, 0.0, 0.0],
            energy_in: 0.125,
            ..Default::default()
        },
    }
}

#[test]
fn document_examples_match_the_implementation() {
    let (l, f) = transcript(0);
    let (udp, _) = transcript(teleop_protocol::params::TRANSPORT_UDP);
    assert_eq!(
        (l.len(), f.len()),
        (7, 5),
        "frames: leader {l:?} follower {f:?}"
    );
    let keys: Vec<u8> = [
        PrivateKey::from_bytes(LEADER_KEY).public().0,
        PrivateKey::from_bytes(FOLLOWER_KEY).public().0,
        PrivateKey::from_bytes(EF).public().0,
        PrivateKey::from_bytes(EL).public().0,
    ]
    .concat();
    let prologue = noise::prologue(&f[0][4..], &l[0][4..]);
    let params = cfg(Role::Follower, AuthMode::Keyed).parameters;
    let mut buf = [0u8; 256];
    let canonical = postcard::to_slice(&params, &mut buf).unwrap().to_vec();
    let mut pbuf = [0u8; 512];
    let plaintext = Message::LeaderState(leader_state())
        .encode(&mut pbuf)
        .unwrap()
        .to_vec();
    let mut failed = Vec::new();
    for (name, bytes) in [
        ("public-keys", keys),
        ("hello", f[0].clone()),
        ("leader-hello", l[0].clone()),
        ("prologue", prologue),
        ("noise-1", f[1].clone()),
        ("noise-2", l[1].clone()),
        ("identity-request", l[2].clone()),
        ("identity", f[2].clone()),
        ("puzzle", l[3].clone()),
        ("puzzle-answer", f[3].clone()),
        ("parameters-canonical", canonical),
        ("parameters-digest", params.digest().to_vec()),
        ("authorised", l[5].clone()),
        ("leader-state-plaintext", plaintext),
        ("sealed-leader-state", l[6].clone()),
        ("datagram-leader-state", udp[6].clone()),
    ] {
        if example(name) != bytes {
            failed.push(format!("example {name} is now:\n{}", hex(&bytes)));
        }
    }
    assert!(failed.is_empty(), "{}", failed.join("\n\n"));
    assert_eq!(
        auth::puzzle_answer(0x8123_4567_89AB_CDEF),
        0xF7B3_D591_E6A2_C481
    );
}

/// The same examples reproduced by another Noise implementation (Python's
/// `noiseprotocol`, from `tests/requirements.txt`, which `scripts/test`
/// installs) from what `PROTOCOL.md` states alone.
#[test]
fn a_second_implementation_reproduces_the_examples() {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/interop/check_examples.py");
    let out = std::process::Command::new("python3")
        .arg(script)
        .output()
        .expect("python3 is needed: install it, then `pip install -r tests/requirements.txt`");
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{script} failed (its packages: `pip install -r tests/requirements.txt`):\n{text}"
    );
    assert!(text.contains("parameters-digest"), "{text}");
}
