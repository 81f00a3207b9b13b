//! What the protocol's integration tests share: fixed keys and a pair of
//! connections stepped against each other in simulated time.
#![allow(dead_code)] // each test file uses a different subset

pub mod fuzz;

use teleop_protocol::auth::{Follower, Followers};
use teleop_protocol::keys::PrivateKey;
use teleop_protocol::message::{AuthMode, Role};
use teleop_protocol::session::{Config, Connection, Event};
use teleop_protocol::validity::Limits;
use teleop_protocol::{CloseCode, FollowerState, LeaderState};

/// The leader's static private key of the tests and examples.
pub const LEADER_KEY: [u8; 32] = [0x4C; 32];
/// The follower's.
pub const FOLLOWER_KEY: [u8; 32] = [0x46; 32];
/// Ephemeral keys (random in a real handshake).
pub const EL: [u8; 32] = [0xE2; 32];
/// The follower's ephemeral key.
pub const EF: [u8; 32] = [0xE1; 32];
/// The leader's puzzle.
pub const PUZZLE: u64 = 0x0123_4567_89AB_CDEF;

pub fn limits() -> Limits {
    Limits {
        position_min: [-3.5, -0.2, -0.2],
        position_max: [3.5, 1.8, 1.8],
        velocity_max: 5.0,
        operator_torque_max: 100.0,
        reaction_torque_max: 5000.0,
        energy_rate_max: 1e6,
        perturbation_max: 1e4,
        cartesian: Default::default(),
    }
}

pub fn key(b: [u8; 32]) -> PrivateKey {
    PrivateKey::from_bytes(b)
}

/// A configuration of `role`: the follower `arm-1` with [`FOLLOWER_KEY`],
/// pinning [`LEADER_KEY`]'s public key; the leader allowing exactly that.
pub fn cfg(role: Role, auth: AuthMode) -> Config {
    // Derived once: a public key costs a scalar multiplication.
    static KEYS: std::sync::OnceLock<(PrivateKey, PrivateKey)> = std::sync::OnceLock::new();
    let (l, f) = KEYS.get_or_init(|| (key(LEADER_KEY), key(FOLLOWER_KEY)));
    Config {
        role,
        auth,
        static_key: Some(if role == Role::Leader {
            l.clone()
        } else {
            f.clone()
        }),
        leader_key: Some(l.public()),
        identity: "arm-1".into(),
        followers: Followers {
            allowed: vec![Follower {
                name: "arm-1".into(),
                key: Some(f.public()),
            }],
            revoked: vec![],
        },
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
            scheme: 0,
            coupling_kp: [100.0; 3],
            coupling_kd: [10.0; 3],
            wave_impedance: [10.0; 3],
            transport: 0,
            system: 0,
        },
    }
}

/// Move bytes both ways until nothing is left to send; returns the leader's
/// frames as they went on the wire.
pub fn drive(l: &mut Connection, f: &mut Connection, now: u64) -> Vec<Vec<u8>> {
    let mut from_leader = Vec::new();
    loop {
        let mut moved = false;
        while let Some(b) = l.poll_transmit() {
            f.handle_bytes(&b, now);
            from_leader.push(b);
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
    from_leader
}

pub fn events(c: &mut Connection) -> Vec<Event> {
    std::iter::from_fn(|| c.poll_event()).collect()
}

pub fn closed_code(evs: &[Event]) -> Option<CloseCode> {
    evs.iter().find_map(|e| match e {
        Event::Closed { code, .. } => Some(*code),
        _ => None,
    })
}

/// A leader and a follower of `lc` and `fc`, handshake driven to its end.
pub fn pair_of(lc: Config, fc: Config) -> (Connection, Connection) {
    let mut l = Connection::server(lc, EL, PUZZLE, 0);
    let mut f = Connection::client(fc, EF, 0);
    drive(&mut l, &mut f, 0);
    (l, f)
}

/// The keyed pair of [`cfg`].
pub fn pair() -> (Connection, Connection) {
    pair_of(
        cfg(Role::Leader, AuthMode::Keyed),
        cfg(Role::Follower, AuthMode::Keyed),
    )
}

/// A follower state at rest, amplifiers off: valid, and enough to feed the
/// leader's watchdog.
pub fn idle_follower_state() -> FollowerState {
    FollowerState {
        time_us: 0,
        echo_delay_us: 0,
        echo_time_us: 0,
        positions: [0.0; 3],
        perturbation: [0.0; 3],
        reaction_torque: [0.0; 3],
        amplifiers: false,
        read: false,
        scheme: teleop_protocol::SchemeData::default(),
    }
}

pub fn leader_state(x: f64) -> LeaderState {
    LeaderState {
        time_us: 5,
        echo_time_us: 0,
        echo_delay_us: 0,
        positions: [x, 0.1, 0.2],
        velocities: [0.0; 3],
        operator_torque: [1.0; 3],
        amplifiers: true,
        read: true,
        scheme: teleop_protocol::SchemeData::default(),
    }
}
