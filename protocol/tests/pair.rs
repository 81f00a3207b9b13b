//! A leader and a follower connection stepped against each other in simulated
//! time, and a hostile peer built from the crate's own encoders.

use teleop_protocol::auth::{self, Sealer};
use teleop_protocol::frame;
use teleop_protocol::message::{AuthMode, Role};
use teleop_protocol::session::{Config, Connection, Event, SendError};
use teleop_protocol::validity::Limits;
use teleop_protocol::{CloseCode, FollowerState, LeaderState, Message, ProtocolError};

const KEY: [u8; 32] = [0x11; 32];
const NL: [u8; 32] = [0xA1; 32];
const NF: [u8; 32] = [0xB2; 32];
const PUZZLE: u64 = 0x0123_4567_89AB_CDEF;

fn limits() -> Limits {
    Limits {
        position_min: [-3.5, -0.2, -0.2],
        position_max: [3.5, 1.8, 1.8],
        velocity_max: 5.0,
        operator_torque_max: 100.0,
        reaction_torque_max: 5000.0,
        perturbation_max: 1e4,
    }
}

fn cfg(role: Role, key: [u8; 32], auth: AuthMode) -> Config {
    Config {
        role,
        auth,
        key: Some(key),
        identity: "arm-1".into(),
        allowed_identities: vec!["arm-1".into()],
        watchdog_us: 20_000,
        handshake_timeout_us: 2_000_000,
        max_rejected_streak: 3,
        max_invalid_streak: 3,
        limits: limits(),
        parameters: teleop_protocol::params::SessionParameters {
            period_us: 1000,
            joints: 3,
            watchdog_ms: 20,
            force_gain: [0.02; 3],
            target_inertia: [0.06; 3],
            target_damping: [0.8; 3],
            target_stiffness: [0.5; 3],
        },
    }
}

/// Move bytes both ways until nothing is left to send.
fn drive(l: &mut Connection, f: &mut Connection, now: u64) {
    loop {
        let mut moved = false;
        while let Some(b) = l.poll_transmit() {
            f.handle_bytes(&b, now);
            moved = true;
        }
        while let Some(b) = f.poll_transmit() {
            l.handle_bytes(&b, now);
            moved = true;
        }
        if !moved {
            break;
        }
    }
}

fn events(c: &mut Connection) -> Vec<Event> {
    std::iter::from_fn(|| c.poll_event()).collect()
}

fn closed_code(evs: &[Event]) -> Option<CloseCode> {
    evs.iter().find_map(|e| match e {
        Event::Closed { code, .. } => Some(*code),
        _ => None,
    })
}

fn pair(lk: [u8; 32], fk: [u8; 32]) -> (Connection, Connection) {
    let mut l = Connection::server(cfg(Role::Leader, lk, AuthMode::Keyed), NL, PUZZLE, 0);
    let mut f = Connection::client(cfg(Role::Follower, fk, AuthMode::Keyed), NF, 0);
    drive(&mut l, &mut f, 0);
    (l, f)
}

fn leader_state(x: f64) -> LeaderState {
    LeaderState {
        time_us: 5,
        echo_time_us: 0,
        echo_delay_us: 0,
        positions: [x, 0.1, 0.2],
        velocities: [0.0; 3],
        operator_torque: [1.0; 3],
        amplifiers: true,
        read: true,
    }
}

#[test]
fn keyed_handshake_then_states_flow_both_ways() {
    let (mut l, mut f) = pair(KEY, KEY);
    assert!(l.is_authorised() && f.is_authorised());
    assert_eq!(
        events(&mut l),
        vec![Event::Authorised {
            peer: "arm-1".into()
        }]
    );
    assert_eq!(
        events(&mut f),
        vec![Event::Authorised {
            peer: "arm-1".into()
        }]
    );
    l.send(&Message::LeaderState(leader_state(0.5))).unwrap();
    let fs = FollowerState {
        time_us: 0,
        echo_delay_us: 0,
        echo_time_us: 5,
        positions: [0.5, 0.1, 0.2],
        perturbation: [0.0; 3],
        reaction_torque: [3.0; 3],
        amplifiers: true,
        read: false,
    };
    f.send(&Message::FollowerState(fs)).unwrap();
    drive(&mut l, &mut f, 1000);
    assert_eq!(events(&mut f), vec![Event::Leader(leader_state(0.5))]);
    assert_eq!(events(&mut l), vec![Event::Follower(fs)]);
}

#[test]
fn wrong_key_is_refused_with_its_own_code() {
    let (mut l, mut f) = pair(KEY, [0x22; 32]);
    assert!(!l.is_authorised() && !f.is_authorised());
    assert_eq!(closed_code(&events(&mut l)), Some(CloseCode::BadKey));
    assert_eq!(closed_code(&events(&mut f)), Some(CloseCode::BadKey));
}

#[test]
fn unknown_identity_is_refused() {
    let mut fc = cfg(Role::Follower, KEY, AuthMode::Keyed);
    fc.identity = "intruder".into();
    let mut l = Connection::server(cfg(Role::Leader, KEY, AuthMode::Keyed), NL, PUZZLE, 0);
    let mut f = Connection::client(fc, NF, 0);
    drive(&mut l, &mut f, 0);
    assert_eq!(
        closed_code(&events(&mut l)),
        Some(CloseCode::UnknownIdentity)
    );
    assert_eq!(
        closed_code(&events(&mut f)),
        Some(CloseCode::UnknownIdentity)
    );
}

/// A hand-rolled follower that answers the puzzle wrongly.
#[test]
fn wrong_puzzle_answer_is_refused() {
    let mut l = Connection::server(cfg(Role::Leader, KEY, AuthMode::Keyed), NL, PUZZLE, 0);
    let clear = |m: &Message| {
        let mut b = [0u8; 256];
        frame::encode(m.encode(&mut b).unwrap())
    };
    l.handle_bytes(
        &clear(&Message::Hello {
            version: teleop_protocol::PROTOCOL_VERSION,
            role: Role::Follower,
            auth: AuthMode::Keyed,
        }),
        0,
    );
    l.handle_bytes(
        &clear(&Message::Identity {
            name: "arm-1".into(),
        }),
        0,
    );
    l.handle_bytes(&clear(&Message::PuzzleAnswer { answer: PUZZLE }), 0); // not reversed
    assert_eq!(closed_code(&events(&mut l)), Some(CloseCode::BadPuzzle));
    assert!(!l.is_authorised());
    // ... and the right answer passes that step
    let mut l = Connection::server(cfg(Role::Leader, KEY, AuthMode::Keyed), NL, PUZZLE, 0);
    l.handle_bytes(
        &clear(&Message::Hello {
            version: teleop_protocol::PROTOCOL_VERSION,
            role: Role::Follower,
            auth: AuthMode::Keyed,
        }),
        0,
    );
    l.handle_bytes(
        &clear(&Message::Identity {
            name: "arm-1".into(),
        }),
        0,
    );
    l.handle_bytes(
        &clear(&Message::PuzzleAnswer {
            answer: PUZZLE.reverse_bits(),
        }),
        0,
    );
    assert_eq!(closed_code(&events(&mut l)), None);
}

#[test]
fn version_and_mode_mismatch_close_with_their_codes() {
    let mut l = Connection::server(cfg(Role::Leader, KEY, AuthMode::Keyed), NL, PUZZLE, 0);
    let mut b = [0u8; 16];
    let hello = Message::Hello {
        version: 99,
        role: Role::Follower,
        auth: AuthMode::Keyed,
    };
    l.handle_bytes(&frame::encode(hello.encode(&mut b).unwrap()), 0);
    assert_eq!(
        closed_code(&events(&mut l)),
        Some(CloseCode::VersionMismatch)
    );

    let mut l = Connection::server(cfg(Role::Leader, KEY, AuthMode::Keyed), NL, PUZZLE, 0);
    let mut f = Connection::client(cfg(Role::Follower, KEY, AuthMode::PuzzleOnly), NF, 0);
    drive(&mut l, &mut f, 0);
    assert_eq!(
        closed_code(&events(&mut l)),
        Some(CloseCode::ConfigMismatch)
    );
}

#[test]
fn puzzle_only_mode_authorises_without_key() {
    let mut lc = cfg(Role::Leader, KEY, AuthMode::PuzzleOnly);
    lc.key = None;
    let mut fc = cfg(Role::Follower, KEY, AuthMode::PuzzleOnly);
    fc.key = None;
    let mut l = Connection::server(lc, NL, PUZZLE, 0);
    let mut f = Connection::client(fc, NF, 0);
    drive(&mut l, &mut f, 0);
    assert!(l.is_authorised() && f.is_authorised());
}

/// Frames as an attacker on the wire would send them: a recorded frame
/// replayed, a frame with a flipped MAC bit; three rejections in a row close.
#[test]
fn replayed_and_forged_frames_are_rejected_and_counted() {
    let (mut l, mut f) = pair(KEY, KEY);
    events(&mut l);
    events(&mut f);
    l.send(&Message::LeaderState(leader_state(0.1))).unwrap();
    let recorded = l.poll_transmit().unwrap();
    f.handle_bytes(&recorded, 100);
    assert_eq!(events(&mut f), vec![Event::Leader(leader_state(0.1))]);
    f.handle_bytes(&recorded, 200);
    assert!(matches!(
        events(&mut f)[..],
        [Event::Rejected(ProtocolError::Replay { .. })]
    ));
    l.send(&Message::LeaderState(leader_state(0.2))).unwrap();
    let mut forged = l.poll_transmit().unwrap();
    let n = forged.len();
    forged[n - 3] ^= 0x40;
    f.handle_bytes(&forged, 300);
    assert_eq!(events(&mut f), vec![Event::Rejected(ProtocolError::BadMac)]);
    assert!(f.is_authorised());
    assert_eq!(f.counters().rejected, 2);
    f.handle_bytes(&recorded, 400);
    let evs = events(&mut f);
    assert_eq!(closed_code(&evs), Some(CloseCode::TooManyRejected));
}

#[test]
fn watchdog_closes_after_silence_and_not_before() {
    let (mut l, mut f) = pair(KEY, KEY);
    events(&mut l);
    l.handle_timeout(20_000);
    assert!(l.is_authorised());
    f.send(&Message::FollowerState(FollowerState {
        time_us: 0,
        echo_delay_us: 0,
        echo_time_us: 0,
        positions: [0.0; 3],
        perturbation: [0.0; 3],
        reaction_torque: [0.0; 3],
        amplifiers: false,
        read: false,
    }))
    .unwrap();
    drive(&mut l, &mut f, 15_000);
    l.handle_timeout(35_000);
    assert!(
        l.is_authorised(),
        "a valid frame at 15 ms restarts the watchdog"
    );
    l.handle_timeout(35_001);
    assert_eq!(closed_code(&events(&mut l)), Some(CloseCode::Watchdog));
}

#[test]
fn half_open_handshake_times_out() {
    let mut l = Connection::server(cfg(Role::Leader, KEY, AuthMode::Keyed), NL, PUZZLE, 0);
    l.handle_timeout(1_999_999);
    assert!(!l.is_closed());
    l.handle_timeout(2_000_001);
    assert_eq!(
        closed_code(&events(&mut l)),
        Some(CloseCode::ProtocolViolation)
    );
}

#[test]
fn out_of_range_values_are_never_sent_and_trip_the_receiver() {
    let (mut l, mut f) = pair(KEY, KEY);
    events(&mut f);
    for bad in [f64::NAN, f64::INFINITY, 10.0] {
        assert!(matches!(
            l.send(&Message::LeaderState(leader_state(bad))),
            Err(SendError::Invalid(_))
        ));
    }
    assert!(l.poll_transmit().is_none(), "nothing was queued");
    // The same values injected at the wire by a peer that knows the session key.
    let sk = auth::session_key(&KEY, &NL, &NF);
    let mut evil = Sealer::new(Some(sk), b'L');
    // seq 1 and 2 were the Parameters and Authorised frames
    evil.seal(&Message::SwitchOff).unwrap();
    evil.seal(&Message::SwitchOff).unwrap();
    for (i, bad) in [f64::NAN, 10.0, f64::NEG_INFINITY].into_iter().enumerate() {
        let p = evil.seal(&Message::LeaderState(leader_state(bad))).unwrap();
        f.handle_bytes(&frame::encode(&p), i as u64);
    }
    let evs = events(&mut f);
    assert_eq!(
        evs.iter()
            .filter(|e| matches!(e, Event::InvalidData(_)))
            .count(),
        3
    );
    assert!(
        !evs.iter().any(|e| matches!(e, Event::Leader(_))),
        "never used"
    );
    assert_eq!(closed_code(&evs), Some(CloseCode::InvalidData));
}

#[test]
fn garbage_and_oversized_frames_close_without_panicking() {
    for bytes in [
        vec![0xFF, 0xFF, 0xFF, 0x7F],
        vec![0, 0, 0, 0],
        vec![3, 0, 0, 0, 0xEE, 0xEE, 0xEE],
    ] {
        let mut l = Connection::server(cfg(Role::Leader, KEY, AuthMode::Keyed), NL, PUZZLE, 0);
        l.handle_bytes(&bytes, 0);
        assert_eq!(
            closed_code(&events(&mut l)),
            Some(CloseCode::ProtocolViolation),
            "{bytes:?}"
        );
    }
}
