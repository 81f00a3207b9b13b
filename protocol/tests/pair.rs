//! A leader and a follower connection stepped against each other in
//! simulated time: the handshake, the session, the watchdog and the checks
//! on what arrives.

mod common;

use common::*;
use teleop_protocol::message::{AuthMode, Role};
use teleop_protocol::session::{Connection, Event, SendError};
use teleop_protocol::{frame, CloseCode, FollowerState, Message, ProtocolError};

#[test]
fn keyed_handshake_then_encrypted_states_flow_both_ways() {
    let (mut l, mut f) = pair();
    assert!(l.is_authorised() && f.is_authorised());
    assert!(l.is_encrypted() && f.is_encrypted());
    assert_eq!(l.peer_key(), Some(key(FOLLOWER_KEY).public()));
    assert_eq!(f.peer_key(), Some(key(LEADER_KEY).public()));
    let up = |peer: &str| vec![Event::Authorised { peer: peer.into() }];
    assert_eq!(events(&mut l), up("arm-1"));
    assert_eq!(events(&mut f), up("arm-1"));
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
        scheme: teleop_protocol::SchemeData::default(),
    };
    f.send(&Message::FollowerState(fs)).unwrap();
    // the plaintext does not appear on the wire
    let wire = l.poll_transmit().unwrap();
    let mut plain = [0u8; 256];
    let body = Message::LeaderState(leader_state(0.5))
        .encode(&mut plain)
        .unwrap()
        .to_vec();
    assert!(!wire.windows(16).any(|w| body.windows(16).any(|b| b == w)));
    f.handle_bytes(&wire, 1000);
    drive(&mut l, &mut f, 1000);
    assert_eq!(events(&mut f), vec![Event::Leader(leader_state(0.5))]);
    assert_eq!(events(&mut l), vec![Event::Follower(fs)]);
}

#[test]
fn version_and_mode_mismatch_close_with_their_codes() {
    let mut l = Connection::server(cfg(Role::Leader, AuthMode::Keyed), EL, PUZZLE, 0);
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
    let (mut l, _f) = pair_of(
        cfg(Role::Leader, AuthMode::Keyed),
        cfg(Role::Follower, AuthMode::PuzzleOnly),
    );
    assert_eq!(
        closed_code(&events(&mut l)),
        Some(CloseCode::ConfigMismatch)
    );
}

#[test]
fn puzzle_only_mode_authorises_without_keys_and_without_encryption() {
    let mut lc = cfg(Role::Leader, AuthMode::PuzzleOnly);
    lc.static_key = None;
    lc.followers.allowed[0].key = None;
    let mut fc = cfg(Role::Follower, AuthMode::PuzzleOnly);
    fc.static_key = None;
    fc.leader_key = None;
    let (l, f) = pair_of(lc.clone(), fc.clone());
    assert!(l.is_authorised() && f.is_authorised());
    assert!(!l.is_encrypted() && !f.is_encrypted());
    // the identity and the puzzle are still checked
    fc.identity = "intruder".into();
    let (mut l, _) = pair_of(lc, fc);
    assert!(events(&mut l)
        .iter()
        .any(|e| matches!(e, Event::Refused(_))));
}

/// Frames as an attacker on the wire would send them: a recorded frame
/// replayed, a frame with a flipped tag bit; three rejections in a row close.
#[test]
fn replayed_and_forged_frames_are_rejected_and_counted() {
    let (mut l, mut f) = pair();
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
    // a frame whose sequence number was rewritten does not verify either
    l.send(&Message::LeaderState(leader_state(0.2))).unwrap();
    let mut renumbered = l.poll_transmit().unwrap();
    renumbered[4] = renumbered[4].wrapping_add(1);
    f.handle_bytes(&renumbered, 350);
    let evs = events(&mut f);
    assert_eq!(evs[0], Event::Rejected(ProtocolError::BadMac));
    assert_eq!(f.counters().rejected, 3);
    assert_eq!(
        closed_code(&evs),
        Some(CloseCode::TooManyRejected),
        "three rejections in a row close"
    );
}

/// Well-sealed frames of a kind not allowed in their direction neither feed
/// the watchdog nor clear the rejection streak.
#[test]
fn tagged_but_not_allowed_frames_close_within_the_streak() {
    let (mut l, mut f) = pair();
    events(&mut l);
    for i in 0..3 {
        // a LeaderState from the follower
        f.send_unchecked(&Message::LeaderState(leader_state(0.1)));
        drive(&mut l, &mut f, 1000 * (i + 1));
    }
    let evs = events(&mut l);
    assert_eq!(
        closed_code(&evs),
        Some(CloseCode::TooManyRejected),
        "{evs:?}"
    );
    // and alone they never kept the watchdog fed
    let (mut l, mut f) = pair();
    for t in [5_000, 10_000, 15_000] {
        f.send_unchecked(&Message::LeaderState(leader_state(0.1)));
        drive(&mut l, &mut f, t);
        f.send(&Message::FollowerState(idle_follower_state()))
            .unwrap();
        drive(&mut l, &mut f, t);
    }
    assert!(
        l.is_authorised(),
        "alternating with valid frames is tolerated"
    );
    f.send_unchecked(&Message::LeaderState(leader_state(0.1)));
    drive(&mut l, &mut f, 30_000);
    l.handle_timeout(35_001);
    assert_eq!(closed_code(&events(&mut l)), Some(CloseCode::Watchdog));
}

#[test]
fn watchdog_closes_after_silence_and_not_before() {
    let (mut l, mut f) = pair();
    events(&mut l);
    l.handle_timeout(20_000);
    assert!(l.is_authorised());
    f.send(&Message::FollowerState(idle_follower_state()))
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
    let mut l = Connection::server(cfg(Role::Leader, AuthMode::Keyed), EL, PUZZLE, 0);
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
    let (mut l, mut f) = pair();
    events(&mut f);
    // two: the third in a row would close the sender (the next test)
    for bad in [f64::NAN, f64::INFINITY] {
        assert!(matches!(
            l.send(&Message::LeaderState(leader_state(bad))),
            Err(SendError::Invalid(_))
        ));
    }
    assert!(l.poll_transmit().is_none(), "nothing was queued");
    // The same values injected by a peer that holds the session keys.
    for (i, bad) in [f64::NAN, 10.0, f64::NEG_INFINITY].into_iter().enumerate() {
        l.send_unchecked(&Message::LeaderState(leader_state(bad)));
        drive(&mut l, &mut f, i as u64);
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

/// The sender's own states out of range close it as received ones close
/// the receiver (`PROTOCOL.md` §5): `max_invalid_streak` (3) refused in a
/// row close with `InvalidData`, which the partner receives; a valid state
/// between them starts the count again.
#[test]
fn a_streak_of_own_out_of_range_states_closes_the_sender_with_invalid_data() {
    let (mut l, mut f) = pair();
    events(&mut l);
    events(&mut f);
    let bad = || Message::LeaderState(leader_state(10.0));
    let refused = |l: &mut Connection| matches!(l.send(&bad()), Err(SendError::Invalid(_)));
    assert!(refused(&mut l) && refused(&mut l));
    l.send(&Message::LeaderState(leader_state(0.5))).unwrap();
    assert!(refused(&mut l) && refused(&mut l));
    assert!(!l.is_closed(), "two in a row since the valid one");
    assert!(refused(&mut l));
    assert!(l.is_closed());
    assert_eq!(
        events(&mut l),
        vec![Event::Closed {
            code: CloseCode::InvalidData,
            by_peer: false
        }]
    );
    drive(&mut l, &mut f, 1000);
    let evs = events(&mut f);
    assert!(evs.contains(&Event::Leader(leader_state(0.5))), "{evs:?}");
    assert_eq!(closed_code(&evs), Some(CloseCode::InvalidData));
}

#[test]
fn garbage_and_oversized_frames_close_without_panicking() {
    for bytes in [
        vec![0xFF, 0xFF, 0xFF, 0x7F],
        vec![0, 0, 0, 0],
        vec![3, 0, 0, 0, 0xEE, 0xEE, 0xEE],
    ] {
        let mut l = Connection::server(cfg(Role::Leader, AuthMode::Keyed), EL, PUZZLE, 0);
        l.handle_bytes(&bytes, 0);
        assert_eq!(
            closed_code(&events(&mut l)),
            Some(CloseCode::ProtocolViolation),
            "{bytes:?}"
        );
    }
}

fn gains(k: f64) -> teleop_protocol::Gains {
    teleop_protocol::Gains {
        force_gain: [k; 3],
        target_inertia: [0.8; 3],
        target_damping: [2.0; 3],
        target_stiffness: [0.5; 3],
    }
}

/// The gain exchange of PROTOCOL.md §10 travels sealed, each message in its
/// own direction only; one sent the other way is refused by the sender and
/// rejected by the receiver.
#[test]
fn gain_messages_travel_in_their_direction_only() {
    use teleop_protocol::GainVerdict;
    let (mut l, mut f) = pair();
    events(&mut l);
    events(&mut f);
    let proposal = Message::GainProposal {
        id: 1,
        ramp_ms: 1000,
        from: gains(0.02),
        to: gains(0.01),
    };
    l.send(&proposal).unwrap();
    drive(&mut l, &mut f, 1000);
    assert_eq!(
        events(&mut f),
        vec![Event::GainProposal {
            id: 1,
            ramp_ms: 1000,
            from: gains(0.02),
            to: gains(0.01)
        }]
    );
    f.send(&Message::GainAnswer {
        id: 1,
        verdict: GainVerdict::OutOfBounds { key: 0, joint: 2 },
    })
    .unwrap();
    l.send(&Message::GainStart {
        id: 1,
        start_us: 77,
    })
    .unwrap();
    drive(&mut l, &mut f, 2000);
    assert_eq!(
        events(&mut l),
        vec![Event::GainAnswer {
            id: 1,
            verdict: GainVerdict::OutOfBounds { key: 0, joint: 2 }
        }]
    );
    assert_eq!(
        events(&mut f),
        vec![Event::GainStart {
            id: 1,
            start_us: 77
        }]
    );
    // The wrong direction: refused when sent, rejected when forced.
    assert_eq!(f.send(&proposal), Err(SendError::NotAuthorised));
    let answer = Message::GainAnswer {
        id: 1,
        verdict: GainVerdict::Accepted,
    };
    assert_eq!(l.send(&answer), Err(SendError::NotAuthorised));
    f.send_unchecked(&proposal);
    drive(&mut l, &mut f, 3000);
    let evs = events(&mut l);
    assert!(
        matches!(
            evs.as_slice(),
            [Event::Rejected(ProtocolError::Unexpected { .. })]
        ),
        "{evs:?}"
    );
    assert!(
        l.is_authorised(),
        "one rejection does not close the session"
    );
}

/// The plaintexts PROTOCOL.md §10.2 gives as examples.
#[test]
fn gain_message_plaintexts_are_those_of_the_document() {
    use teleop_protocol::GainVerdict;
    let enc = |m: &Message| {
        let mut b = [0u8; 512];
        m.encode(&mut b).unwrap().to_vec()
    };
    let accepted = Message::GainAnswer {
        id: 1,
        verdict: GainVerdict::Accepted,
    };
    assert_eq!(enc(&accepted), [0x0e, 0x01, 0x00]);
    let refused = Message::GainAnswer {
        id: 1,
        verdict: GainVerdict::OutOfBounds { key: 0, joint: 2 },
    };
    assert_eq!(enc(&refused), [0x0e, 0x01, 0x02, 0x00, 0x02]);
    let start = Message::GainStart {
        id: 1,
        start_us: 1000,
    };
    assert_eq!(enc(&start), [0x0f, 0x01, 0xe8, 0x07]);
    let p = enc(&Message::GainProposal {
        id: 1,
        ramp_ms: 1000,
        from: gains(0.02),
        to: gains(0.01),
    });
    assert_eq!(p.len(), 1 + 1 + 2 + 2 * 96);
    assert_eq!(&p[..4], [0x0d, 0x01, 0xe8, 0x07]);
    for m in [accepted, refused, start] {
        assert_eq!(Message::decode(&enc(&m)).unwrap(), m);
    }
}

#[test]
fn a_busy_leader_answers_a_complete_handshake_with_a_sealed_busy_in_place_of_authorised() {
    let mut l = Connection::server(cfg(Role::Leader, AuthMode::Keyed), EL, PUZZLE, 0);
    let mut f = Connection::client(cfg(Role::Follower, AuthMode::Keyed), EF, 0);
    l.set_busy(true);
    let frames = drive(&mut l, &mut f, 0);
    assert!(!l.is_authorised() && !f.is_authorised());
    let (le, fe) = (events(&mut l), events(&mut f));
    assert_eq!(closed_code(&le), Some(CloseCode::Busy), "{le:?}");
    assert_eq!(closed_code(&fe), Some(CloseCode::Busy), "{fe:?}");
    assert!(!fe.iter().any(|e| matches!(e, Event::Authorised { .. })));
    // The Close went sealed, after the verdict: an unauthenticated peer
    // learns nothing of whether a session is live.
    assert!(
        l.is_encrypted() && frames.len() >= 4,
        "{} frames",
        frames.len()
    );
}
