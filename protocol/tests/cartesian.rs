//! The 6-DOF system's state frames (`PROTOCOL.md` §2.2): they flow in a
//! session whose parameters say `system` = 1, the 3-DOF frames are refused
//! there (and the 6-DOF ones in a system-0 session), an invalid value is
//! not used, and a system mismatch closes the handshake naming both pairs.

mod common;

use common::*;
use teleop_protocol::message::{AuthMode, CartesianFollowerState, CartesianLeaderState, Role};
use teleop_protocol::params::SYSTEM_CRS_A465;
use teleop_protocol::session::{Config, Connection, Event, SendError};
use teleop_protocol::{CloseCode, Message};

fn six(role: Role) -> Config {
    let mut c = cfg(role, AuthMode::Keyed);
    c.parameters.system = SYSTEM_CRS_A465;
    c.parameters.joints = 6;
    c
}

fn leader() -> CartesianLeaderState {
    CartesianLeaderState {
        time_us: 7,
        echo_time_us: 0,
        echo_delay_us: 0,
        index: 1,
        position: [0.25, 0.0, 0.23],
        orientation: [1.0, 0.0, 0.0, 0.0],
        twist: [0.01, 0.0, -0.02, 0.0, 0.0, 0.1],
        button: false,
        joints: [0.1, -0.1, 0.2, -0.2, 0.3, -0.3, 0.0],
        amplifiers: true,
        read: true,
    }
}

fn follower() -> CartesianFollowerState {
    CartesianFollowerState {
        time_us: 9,
        echo_time_us: 7,
        echo_delay_us: 3,
        index: 1,
        wrench: [0.0, 0.0, 12.5, 0.0, 0.0, 0.0],
        engaged: true,
        joints: [0.0, 0.4, 0.6, 0.0, 0.8, 0.0],
        reaction_torque: [0.0, 5.0, -3.0, 0.0, 0.1, 0.0],
        amplifiers: true,
        read: true,
    }
}

#[test]
fn cartesian_states_flow_in_a_system_1_session() {
    let (mut l, mut f) = pair_of(six(Role::Leader), six(Role::Follower));
    assert!(l.is_authorised() && f.is_authorised());
    events(&mut l);
    events(&mut f);
    l.send(&Message::CartesianLeaderState(leader())).unwrap();
    f.send(&Message::CartesianFollowerState(follower()))
        .unwrap();
    drive(&mut l, &mut f, 1000);
    assert_eq!(events(&mut f), vec![Event::CartesianLeader(leader())]);
    assert_eq!(events(&mut l), vec![Event::CartesianFollower(follower())]);
    // The 3-DOF frame is not this session's: rejected, not used.
    let before = f.counters().rejected;
    l.send_unchecked(&Message::LeaderState(leader_state(0.5)));
    drive(&mut l, &mut f, 2000);
    let evs = events(&mut f);
    assert!(
        !evs.iter().any(|e| matches!(e, Event::Leader(_))),
        "{evs:?}"
    );
    assert_eq!(f.counters().rejected, before + 1);
}

#[test]
fn cartesian_states_are_refused_in_a_system_0_session() {
    let (mut l, mut f) = pair();
    events(&mut f);
    l.send_unchecked(&Message::CartesianLeaderState(leader()));
    drive(&mut l, &mut f, 1000);
    let evs = events(&mut f);
    assert!(
        !evs.iter().any(|e| matches!(e, Event::CartesianLeader(_))),
        "{evs:?}"
    );
    assert_eq!(f.counters().rejected, 1);
}

#[test]
fn invalid_cartesian_values_are_not_sent_and_not_used() {
    let (mut l, mut f) = pair_of(six(Role::Leader), six(Role::Follower));
    events(&mut l);
    events(&mut f);
    let mut bad = leader();
    bad.orientation = [0.9, 0.0, 0.0, 0.0];
    match l.send(&Message::CartesianLeaderState(bad)) {
        Err(SendError::Invalid(v)) => assert_eq!(v.variable, "orientation_norm"),
        other => panic!("{other:?}"),
    }
    // Sent anyway (a hostile or broken peer): the receiver does not use it.
    let mut nan = follower();
    nan.wrench[4] = f64::NAN;
    f.send_unchecked(&Message::CartesianFollowerState(nan));
    drive(&mut l, &mut f, 1000);
    let evs = events(&mut l);
    assert!(
        evs.iter()
            .any(|e| matches!(e, Event::InvalidData(v) if v.variable == "wrench" && v.joint == 4)),
        "{evs:?}"
    );
    assert!(!evs.iter().any(|e| matches!(e, Event::CartesianFollower(_))));
    let mut out = follower();
    out.joints[1] = 4.0;
    f.send_unchecked(&Message::CartesianFollowerState(out));
    drive(&mut l, &mut f, 2000);
    assert!(events(&mut l)
        .iter()
        .any(|e| matches!(e, Event::InvalidData(v) if v.variable == "joints" && v.joint == 1)));
}

#[test]
fn a_system_mismatch_closes_the_handshake_naming_both_pairs() {
    let mut l = Connection::server(six(Role::Leader), EL, PUZZLE, 0);
    let mut f = Connection::client(cfg(Role::Follower, AuthMode::Keyed), EF, 0);
    drive(&mut l, &mut f, 0);
    let evs = events(&mut l);
    assert_eq!(
        closed_code(&evs),
        Some(CloseCode::ConfigMismatch),
        "{evs:?}"
    );
    let m = evs
        .iter()
        .find_map(|e| match e {
            Event::ParameterMismatch(m) => Some(m.to_string()),
            _ => None,
        })
        .unwrap();
    assert!(
        m.contains("robot / device") && m.contains("crs-a465") && m.contains("leader-3dof"),
        "{m}"
    );
}
