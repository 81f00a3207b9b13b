//! Attacks on the handshake, sans-IO: refusals that look alike on the wire,
//! a leader that is not the pinned one, a man in the middle rewriting Hello,
//! and a recorded session replayed into a new connection.

mod common;

use common::*;
use teleop_protocol::keys::PrivateKey;
use teleop_protocol::message::{AuthMode, Role};
use teleop_protocol::session::{Config, Connection, Event};
use teleop_protocol::{auth::Refusal, frame, CloseCode, Message};

/// Run a handshake of `fc` against the standard leader; `tamper` may
/// rewrite the follower's frames (in order) before the leader sees them and
/// the follower's handling of the leader's frames is skipped where it says so.
/// Returns the leader's events and the frames it sent.
fn refused(fc: Config, wrong_answer: bool) -> (Vec<Event>, Vec<Vec<u8>>, Vec<Event>) {
    let mut l = Connection::server(cfg(Role::Leader, AuthMode::Keyed), EL, PUZZLE, 0);
    let mut f = Connection::client(fc, EF, 0);
    let mut wire = Vec::new();
    for _ in 0..20 {
        while let Some(b) = f.poll_transmit() {
            l.handle_bytes(&b, 0);
        }
        let mut any = false;
        while let Some(b) = l.poll_transmit() {
            any = true;
            let is_puzzle = wire.len() == 3; // Hello, Handshake, IdentityRequest, Puzzle
            wire.push(b.clone());
            if wrong_answer && is_puzzle {
                // A follower that answers without reversing the bits.
                f.send_unchecked(&Message::PuzzleAnswer { answer: PUZZLE });
            } else {
                f.handle_bytes(&b, 0);
            }
        }
        if !any && f.poll_transmit().is_none() {
            break;
        }
    }
    (events(&mut l), wire, events(&mut f))
}

fn refusal(evs: &[Event]) -> Option<Refusal> {
    evs.iter().find_map(|e| match e {
        Event::Refused(r) => Some(r.clone()),
        _ => None,
    })
}

/// Sizes of the frames, and the last message as the follower reads it.
fn shape(wire: &[Vec<u8>]) -> Vec<usize> {
    wire.iter().map(Vec::len).collect()
}

#[test]
fn unknown_identity_revoked_key_wrong_key_and_bad_puzzle_look_the_same_on_the_wire() {
    let other = PrivateKey::from_bytes([0x99; 32]);
    let mut unknown = cfg(Role::Follower, AuthMode::Keyed);
    unknown.identity = "intruder".into();
    let mut wrong_key = cfg(Role::Follower, AuthMode::Keyed);
    wrong_key.static_key = Some(other.clone());
    // a leader that has revoked `other`
    let cases: Vec<(&str, Config, bool)> = vec![
        ("unknown identity", unknown, false),
        ("wrong key", wrong_key.clone(), false),
        ("bad puzzle", cfg(Role::Follower, AuthMode::Keyed), true),
    ];
    let mut shapes = Vec::new();
    for (what, fc, wrong_answer) in cases {
        let (lev, wire, fev) = refused(fc, wrong_answer);
        let r = refusal(&lev).unwrap_or_else(|| panic!("{what}: {lev:?}"));
        println!(
            "{what}: leader logs {r}; {} frames {:?}",
            wire.len(),
            shape(&wire)
        );
        assert_eq!(closed_code(&lev), Some(CloseCode::Refused), "{what}");
        if !wrong_answer {
            assert_eq!(
                fev.last(),
                Some(&Event::Closed {
                    code: CloseCode::Refused,
                    by_peer: true
                }),
                "{what}: {fev:?}"
            );
        }
        shapes.push(shape(&wire));
    }
    // revoked: the leader lists `other` as revoked
    let mut lc = cfg(Role::Leader, AuthMode::Keyed);
    lc.followers.revoked.push(other.public());
    let mut l = Connection::server(lc, EL, PUZZLE, 0);
    let mut f = Connection::client(wrong_key, EF, 0);
    let wire = drive(&mut l, &mut f, 0);
    let lev = events(&mut l);
    assert!(
        matches!(refusal(&lev), Some(Refusal::RevokedKey { .. })),
        "{lev:?}"
    );
    shapes.push(shape(&wire));
    assert!(
        shapes.windows(2).all(|w| w[0] == w[1]),
        "frame sizes differ between refusals: {shapes:?}"
    );
}

#[test]
fn a_leader_without_the_pinned_key_cannot_complete_the_handshake() {
    // The follower pins a key the leader does not hold: the leader cannot
    // read the follower's first message.
    let mut fc = cfg(Role::Follower, AuthMode::Keyed);
    fc.leader_key = Some(PrivateKey::from_bytes([0x77; 32]).public());
    let (mut l, mut f) = pair_of(cfg(Role::Leader, AuthMode::Keyed), fc);
    assert_eq!(
        closed_code(&events(&mut l)),
        Some(CloseCode::HandshakeFailed)
    );
    assert_eq!(
        closed_code(&events(&mut f)),
        Some(CloseCode::HandshakeFailed)
    );
    // An impostor that replays a real leader's answer from another session:
    // the follower itself refuses it.
    let mut l1 = Connection::server(cfg(Role::Leader, AuthMode::Keyed), EL, PUZZLE, 0);
    let mut f1 = Connection::client(cfg(Role::Follower, AuthMode::Keyed), EF, 0);
    let leader_frames = drive(&mut l1, &mut f1, 0);
    let mut f2 = Connection::client(cfg(Role::Follower, AuthMode::Keyed), [0x5A; 32], 0);
    f2.handle_bytes(&leader_frames[0], 0); // Hello
    f2.handle_bytes(&leader_frames[1], 0); // the other session's Noise answer
    let evs = events(&mut f2);
    assert_eq!(
        evs.last(),
        Some(&Event::Closed {
            code: CloseCode::HandshakeFailed,
            by_peer: false
        }),
        "{evs:?}"
    );
    assert!(!f2.is_authorised());
}

/// A proxy that rewrites the follower's first frame.
fn with_rewritten_hello(rewrite: impl Fn(&mut Vec<u8>)) -> (Vec<Event>, Vec<Event>) {
    let mut l = Connection::server(cfg(Role::Leader, AuthMode::Keyed), EL, PUZZLE, 0);
    let mut f = Connection::client(cfg(Role::Follower, AuthMode::Keyed), EF, 0);
    let mut first = f.poll_transmit().unwrap();
    rewrite(&mut first);
    l.handle_bytes(&first, 0);
    drive(&mut l, &mut f, 0);
    assert!(!l.is_authorised() && !f.is_authorised());
    (events(&mut l), events(&mut f))
}

#[test]
fn a_man_in_the_middle_rewriting_hello_makes_the_handshake_fail() {
    // Hello{version V, Follower, Keyed} = len 4 ‖ 00 V 01 00
    let v = teleop_protocol::PROTOCOL_VERSION as u8;
    let (l, _) = with_rewritten_hello(|b| b[5] = 2);
    assert_eq!(closed_code(&l), Some(CloseCode::VersionMismatch));
    let (l, _) = with_rewritten_hello(|b| b[7] = 1); // auth → PuzzleOnly
    assert_eq!(closed_code(&l), Some(CloseCode::ConfigMismatch));
    // The same Hello in other bytes (version as the two-byte varint 80|V 00)
    // passes every field check, but the prologue binds the bytes: Noise fails.
    let (l, f) = with_rewritten_hello(|b| *b = vec![5, 0, 0, 0, 0, 0x80 | v, 0x00, 1, 0]);
    assert_eq!(closed_code(&l), Some(CloseCode::HandshakeFailed), "{l:?}");
    assert_eq!(closed_code(&f), Some(CloseCode::HandshakeFailed), "{f:?}");
    // Rewriting the leader's Hello on its way to the follower fails the same way.
    let mut l = Connection::server(cfg(Role::Leader, AuthMode::Keyed), EL, PUZZLE, 0);
    let mut f = Connection::client(cfg(Role::Follower, AuthMode::Keyed), EF, 0);
    l.handle_bytes(&f.poll_transmit().unwrap(), 0);
    let hello = l.poll_transmit().unwrap();
    assert_eq!(hello, frame::encode(&[0, v, 0, 0]));
    f.handle_bytes(&[5, 0, 0, 0, 0, 0x80 | v, 0x00, 0, 0], 0);
    drive(&mut l, &mut f, 0);
    assert_eq!(
        closed_code(&events(&mut l)),
        Some(CloseCode::HandshakeFailed)
    );
}

#[test]
fn a_recorded_session_replayed_into_a_new_connection_is_refused() {
    // Record everything the follower sends in one good session.
    let mut l = Connection::server(cfg(Role::Leader, AuthMode::Keyed), EL, PUZZLE, 0);
    let mut f = Connection::client(cfg(Role::Follower, AuthMode::Keyed), EF, 0);
    let mut recorded = Vec::new();
    for _ in 0..10 {
        while let Some(b) = f.poll_transmit() {
            l.handle_bytes(&b, 0);
            recorded.push(b);
        }
        while let Some(b) = l.poll_transmit() {
            f.handle_bytes(&b, 0);
        }
    }
    assert!(l.is_authorised());
    // Replay it to a leader with a fresh ephemeral key and puzzle.
    let mut l2 = Connection::server(cfg(Role::Leader, AuthMode::Keyed), [0x3C; 32], 42, 0);
    for b in &recorded {
        l2.handle_bytes(b, 0);
    }
    let evs = events(&mut l2);
    assert!(!l2.is_authorised(), "{evs:?}");
    assert_eq!(
        closed_code(&evs),
        Some(CloseCode::ProtocolViolation),
        "{evs:?}"
    );
    assert!(evs.contains(&Event::Rejected(teleop_protocol::ProtocolError::BadMac)));
}

/// An on-path relay removes the one sealed `SwitchOff` frame (picked out by
/// its length) and forwards the rest: the follower sees the sequence gap and
/// closes, and the next state's `amplifiers = false` is never used.
#[test]
fn a_man_in_the_middle_removing_a_frame_closes_the_session() {
    let (mut l, mut f) = pair();
    assert!(l.is_authorised() && f.is_authorised());
    events(&mut l);
    events(&mut f);
    l.send(&Message::SwitchOff).unwrap();
    let mut st = leader_state(0.5);
    st.amplifiers = false;
    l.send(&Message::LeaderState(st)).unwrap();
    let mut removed = 0;
    while let Some(b) = l.poll_transmit() {
        if b.len() == 4 + 8 + 1 + 16 {
            removed += 1;
            continue;
        }
        f.handle_bytes(&b, 1000);
    }
    assert_eq!(
        removed, 1,
        "the SwitchOff frame is the only one of its length"
    );
    let evs = events(&mut f);
    assert!(
        evs.iter().any(|e| matches!(
            e,
            Event::Closed {
                code: CloseCode::ProtocolViolation,
                ..
            }
        )),
        "the gap closes: {evs:?}"
    );
    assert!(!evs.iter().any(|e| matches!(e, Event::Leader(_))));
    assert!(!f.is_authorised());
}

#[test]
fn a_follower_with_no_pinned_leader_key_refuses_before_any_noise_message() {
    let mut fc = cfg(Role::Follower, AuthMode::Keyed);
    fc.leader_key = None;
    let mut l = Connection::server(cfg(Role::Leader, AuthMode::Keyed), EL, PUZZLE, 0);
    let mut f = Connection::client(fc, EF, 0);
    let hello = f.poll_transmit().unwrap();
    l.handle_bytes(&hello, 0);
    f.handle_bytes(&l.poll_transmit().unwrap(), 0); // the leader's Hello
    let sent: Vec<Vec<u8>> = std::iter::from_fn(|| f.poll_transmit()).collect();
    assert_eq!(
        sent.iter()
            .map(|b| Message::decode(&b[4..]).unwrap())
            .collect::<Vec<_>>(),
        vec![Message::Close {
            code: CloseCode::HandshakeFailed
        }],
        "a clear Close and no Noise message"
    );
    assert!(f.is_closed() && !f.is_authorised());
}

#[test]
fn a_follower_whose_noise_answer_fails_closes_in_the_clear_and_the_leader_reads_it() {
    let mut l = Connection::server(cfg(Role::Leader, AuthMode::Keyed), EL, PUZZLE, 0);
    let mut f = Connection::client(cfg(Role::Follower, AuthMode::Keyed), EF, 0);
    l.handle_bytes(&f.poll_transmit().unwrap(), 0); // Hello
    f.handle_bytes(&l.poll_transmit().unwrap(), 0); // Hello
    l.handle_bytes(&f.poll_transmit().unwrap(), 0); // Noise message 1
    let mut m2 = l.poll_transmit().unwrap();
    let last = m2.len() - 1;
    m2[last] ^= 1; // the tag of message 2 no longer verifies
    f.handle_bytes(&m2, 0);
    f.handle_bytes(&l.poll_transmit().unwrap(), 0); // sealed IdentityRequest
    let close = f.poll_transmit().unwrap();
    assert_eq!(
        Message::decode(&close[4..]),
        Ok(Message::Close {
            code: CloseCode::HandshakeFailed
        })
    );
    l.handle_bytes(&close, 0);
    assert_eq!(
        events(&mut l).last(),
        Some(&Event::Closed {
            code: CloseCode::HandshakeFailed,
            by_peer: true
        }),
        "the leader, channel up, still takes the clear Close at the edge"
    );
}

#[test]
fn a_clear_close_in_the_session_is_a_rejected_frame() {
    let (mut l, _f) = pair();
    events(&mut l);
    let mut b = [0u8; 8];
    let clear = frame::encode(
        Message::Close {
            code: CloseCode::Normal,
        }
        .encode(&mut b)
        .unwrap(),
    );
    l.handle_bytes(&clear, 1);
    let evs = events(&mut l);
    assert!(
        matches!(evs.as_slice(), [Event::Rejected(_)]),
        "not a close: {evs:?}"
    );
    assert!(l.is_authorised());
}

#[test]
fn identities_outside_the_character_set_are_undecodable() {
    use teleop_protocol::message::valid_identity;
    let long = "a".repeat(65);
    for bad in ["", "a b", "arm/1", "ärm", "arm\n", long.as_str()] {
        assert!(!valid_identity(bad), "{bad:?}");
        let mut buf = [0u8; 128];
        let m = Message::Identity { name: bad.into() };
        let bytes = m.encode(&mut buf).unwrap();
        assert!(Message::decode(bytes).is_err(), "{bad:?} decoded");
    }
    for good in ["follower-1", "arm_2.lab", "A", &"z".repeat(64)] {
        assert!(valid_identity(good), "{good:?}");
        let mut buf = [0u8; 128];
        let m = Message::Identity { name: good.into() };
        assert_eq!(Message::decode(m.encode(&mut buf).unwrap()), Ok(m.clone()));
    }
}
