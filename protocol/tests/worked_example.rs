//! The worked examples of `PROTOCOL.md` are checked against the implementation:
//! the hex blocks are read out of the document itself.

use teleop_protocol::auth::{self, Sealer};
use teleop_protocol::frame;
use teleop_protocol::message::{AuthMode, Role};
use teleop_protocol::params::SessionParameters;
use teleop_protocol::{LeaderState, Message};

/// Hex bytes of the code block that follows `<!-- example: NAME -->` in PROTOCOL.md.
fn example(name: &str) -> Vec<u8> {
    let doc = include_str!("../PROTOCOL.md");
    let marker = format!("<!-- example: {name} -->");
    let start = doc
        .find(&marker)
        .unwrap_or_else(|| panic!("no example {name}"))
        + marker.len();
    let block = &doc[start..];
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

fn clear(m: &Message) -> Vec<u8> {
    let mut b = [0u8; 512];
    frame::encode(m.encode(&mut b).unwrap())
}

fn hello() -> Vec<u8> {
    clear(&Message::Hello {
        version: 2,
        role: Role::Follower,
        auth: AuthMode::Keyed,
    })
}

fn puzzle() -> Vec<u8> {
    clear(&Message::Puzzle {
        challenge: 0x0123_4567_89AB_CDEF,
    })
}

fn params() -> SessionParameters {
    SessionParameters {
        period_us: 1000,
        joints: 3,
        watchdog_ms: 50,
        force_gain: [0.02; 3],
        target_inertia: [0.06, 0.06, 0.04],
        target_damping: [0.8, 0.8, 0.5],
        target_stiffness: [0.5; 3],
    }
}

fn sealed_parameters() -> Vec<u8> {
    let sk = auth::session_key(&[0x11; 32], &[0xA1; 32], &[0xB2; 32]);
    let mut s = Sealer::new(Some(sk), b'L');
    let parameters = params();
    frame::encode(
        &s.seal(&Message::Parameters {
            parameters,
            digest: parameters.digest(),
        })
        .unwrap(),
    )
}

fn sealed_state() -> Vec<u8> {
    let sk = auth::session_key(&[0x11; 32], &[0xA1; 32], &[0xB2; 32]);
    let mut s = Sealer::new(Some(sk), b'L');
    let parameters = params();
    s.seal(&Message::Parameters {
        parameters,
        digest: parameters.digest(),
    })
    .unwrap();
    s.seal(&Message::Authorised { watchdog_ms: 50 }).unwrap();
    let state = LeaderState {
        time_us: 1000,
        echo_time_us: 900,
        echo_delay_us: 40,
        positions: [0.5, 0.0, -0.25],
        velocities: [0.0; 3],
        operator_torque: [1.5, 0.0, 0.0],
        amplifiers: true,
        read: true,
    };
    frame::encode(&s.seal(&Message::LeaderState(state)).unwrap())
}

#[test]
fn document_examples_match_the_implementation() {
    // On a wire change the message prints the implementation's bytes, laid
    // out as the document's blocks, to paste in.
    for (name, bytes) in [
        ("hello", hello()),
        ("puzzle", puzzle()),
        ("sealed-parameters", sealed_parameters()),
        ("sealed-leader-state", sealed_state()),
    ] {
        assert_eq!(
            example(name),
            bytes,
            "example {name} is now:\n{}",
            hex(&bytes)
        );
    }
    // and they decode back
    assert_eq!(
        Message::decode(&hello()[4..]).unwrap(),
        Message::Hello {
            version: 2,
            role: Role::Follower,
            auth: AuthMode::Keyed
        }
    );
    assert_eq!(
        auth::puzzle_answer(0x0123_4567_89AB_CDEF),
        0xF7B3_D591_E6A2_C480
    );
}
