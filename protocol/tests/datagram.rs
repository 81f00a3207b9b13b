//! UDP sessions (`PROTOCOL.md` §9) in simulated time: states in datagrams,
//! everything else on the stream; duplicates and old datagrams counted and
//! harmless; reordered fresh ones delivered; forged ones and wrong kinds
//! closing within the rejection streak; the watchdog fed only by used ones.

mod common;

use common::*;
use teleop_protocol::message::{AuthMode, Message, Role};
use teleop_protocol::params::TRANSPORT_UDP;
use teleop_protocol::session::{Config, Connection, Event};
use teleop_protocol::CloseCode;

fn udp(role: Role, auth: AuthMode) -> Config {
    let mut c = cfg(role, auth);
    c.parameters.transport = TRANSPORT_UDP;
    if auth == AuthMode::PuzzleOnly {
        c.static_key = None;
        c.leader_key = None;
        c.followers.allowed[0].key = None;
    }
    c
}

fn udp_pair(auth: AuthMode) -> (Connection, Connection) {
    let (l, f) = pair_of(udp(Role::Leader, auth), udp(Role::Follower, auth));
    assert!(l.is_authorised() && f.is_authorised());
    (l, f)
}

/// The follower's next state datagram.
fn datagram(f: &mut Connection) -> Vec<u8> {
    f.send(&Message::FollowerState(idle_follower_state()))
        .unwrap();
    assert_eq!(f.poll_transmit(), None, "a state went to the stream");
    f.poll_datagram().expect("no datagram")
}

fn states(l: &mut Connection) -> usize {
    events(l)
        .iter()
        .filter(|e| matches!(e, Event::Follower(_)))
        .count()
}

#[test]
fn states_travel_as_datagrams_and_control_messages_on_the_stream() {
    for auth in [AuthMode::Keyed, AuthMode::PuzzleOnly] {
        let (mut l, mut f) = udp_pair(auth);
        events(&mut l);
        let d = datagram(&mut f);
        l.handle_datagram(&d, 10);
        assert_eq!(states(&mut l), 1, "{auth:?}");
        // Control messages stay on the stream.
        f.send(&Message::SwitchOff).unwrap();
        assert!(f.poll_datagram().is_none());
        drive(&mut l, &mut f, 10);
        assert!(events(&mut l).contains(&Event::PartnerSwitchOff));
        // Duplicated: counted, not used, harmless.
        l.handle_datagram(&d, 11);
        assert_eq!(states(&mut l), 0);
        assert_eq!(l.counters().duplicates, 1);
        assert!(l.is_authorised());
    }
}

#[test]
fn a_tcp_session_sends_no_datagrams_and_takes_none() {
    let (mut l, mut f) = pair();
    f.send(&Message::FollowerState(idle_follower_state()))
        .unwrap();
    assert!(f.poll_datagram().is_none() && f.poll_transmit().is_some());
    let (_, mut u) = udp_pair(AuthMode::Keyed);
    let d = datagram(&mut u);
    events(&mut l);
    l.handle_datagram(&d, 0);
    assert_eq!(l.counters().rejected, 1, "{:?}", events(&mut l));
}

#[test]
fn reordered_fresh_datagrams_are_delivered_old_and_duplicate_ones_counted() {
    let (mut l, mut f) = udp_pair(AuthMode::Keyed);
    events(&mut l);
    let ds: Vec<Vec<u8>> = (0..300).map(|_| datagram(&mut f)).collect();
    // 0, 2, 1 (reordered), then 299 (skips 296), then 10 (too old: 289 below).
    for i in [0, 2, 1, 299, 10, 299, 100] {
        l.handle_datagram(&ds[i], 1);
    }
    let c = l.counters();
    assert_eq!(states(&mut l), 5, "{c:?}");
    assert_eq!(
        (c.reordered, c.skipped, c.too_old, c.duplicates, c.rejected),
        (2, 1 + 296, 1, 1, 0),
        "{c:?}"
    );
    assert!(l.is_authorised());
}

#[test]
fn forged_datagrams_are_rejected_and_a_streak_of_them_closes() {
    let (mut l, mut f) = udp_pair(AuthMode::Keyed);
    events(&mut l);
    let good = datagram(&mut f);
    let mut forged = datagram(&mut f);
    forged[20] ^= 1;
    l.handle_datagram(&forged, 1);
    l.handle_datagram(&good, 1);
    assert_eq!(l.counters().rejected, 1);
    assert!(l.is_authorised(), "one forged datagram between good ones");
    // The forged one did not use up its nonce: the true one still counts.
    let mut fixed = forged.clone();
    fixed[20] ^= 1;
    l.handle_datagram(&fixed, 1);
    assert_eq!(states(&mut l), 2);
    for k in 0..3u8 {
        let junk: Vec<u8> = (0..120u8).map(|i| i.wrapping_mul(37) ^ k).collect();
        l.handle_datagram(&junk, 2);
    }
    assert_eq!(
        closed_code(&events(&mut l)),
        Some(CloseCode::TooManyRejected)
    );
}

#[test]
fn well_sealed_datagrams_of_the_wrong_kind_close_within_the_streak() {
    let (mut l, mut f) = udp_pair(AuthMode::Keyed);
    events(&mut l);
    for _ in 0..3 {
        f.send_datagram_unchecked(&Message::LeaderState(leader_state(0.1)));
        let d = f.poll_datagram().unwrap();
        l.handle_datagram(&d, 1);
    }
    assert_eq!(
        closed_code(&events(&mut l)),
        Some(CloseCode::TooManyRejected)
    );
    // The other system's state frame in a datagram (§2.2) counts in the
    // streak too, as it does on the stream.
    let (mut l, mut f) = udp_pair(AuthMode::Keyed);
    events(&mut l);
    let six_dof = teleop_protocol::message::CartesianFollowerState {
        time_us: 9,
        echo_time_us: 0,
        echo_delay_us: 0,
        index: 1,
        wrench: [0.0; 6],
        engaged: false,
        joints: [0.0; 6],
        reaction_torque: [0.0; 6],
        amplifiers: true,
        read: true,
    };
    for _ in 0..3 {
        f.send_datagram_unchecked(&Message::CartesianFollowerState(six_dof));
        let d = f.poll_datagram().unwrap();
        l.handle_datagram(&d, 1);
    }
    assert_eq!(
        closed_code(&events(&mut l)),
        Some(CloseCode::TooManyRejected)
    );
    // A stream frame replayed as a datagram is not one.
    let (mut l, mut f) = udp_pair(AuthMode::Keyed);
    f.send(&Message::SwitchOff).unwrap();
    let frame = f.poll_transmit().unwrap();
    events(&mut l);
    l.handle_datagram(&frame[4..], 1);
    assert_eq!(l.counters().rejected, 1);
}

#[test]
fn only_used_datagrams_feed_the_watchdog() {
    let (mut l, mut f) = udp_pair(AuthMode::Keyed);
    let d = datagram(&mut f);
    l.handle_datagram(&d, 15_000);
    l.handle_timeout(30_000);
    assert!(l.is_authorised(), "fed at 15 ms, watchdog 20 ms");
    // Replays of a good datagram keep nothing alive.
    for t in (31_000..40_000).step_by(1000) {
        l.handle_datagram(&d, t);
    }
    l.handle_timeout(36_000);
    assert_eq!(closed_code(&events(&mut l)), Some(CloseCode::Watchdog));
}
