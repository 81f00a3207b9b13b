//! Property tests: encode/decode round trips; arbitrary bytes never panic.

use proptest::prelude::*;
use teleop_protocol::message::{AuthMode, Role};
use teleop_protocol::session::{Config, Connection};
use teleop_protocol::validity::Limits;
use teleop_protocol::{FollowerState, LeaderState, Message};

fn arr() -> impl Strategy<Value = [f64; 3]> {
    prop::array::uniform3(any::<f64>())
}

fn message() -> impl Strategy<Value = Message> {
    prop_oneof![
        (any::<u16>(), any::<bool>(), any::<bool>()).prop_map(|(version, r, a)| Message::Hello {
            version,
            role: if r { Role::Leader } else { Role::Follower },
            auth: if a {
                AuthMode::Keyed
            } else {
                AuthMode::PuzzleOnly
            },
        }),
        "[a-z0-9-]{0,64}".prop_map(|name| Message::Identity { name }),
        any::<u64>().prop_map(|challenge| Message::Puzzle { challenge }),
        (any::<[u8; 32]>(), any::<[u8; 32]>())
            .prop_map(|(nonce, mac)| Message::KeyResponse { nonce, mac }),
        (
            any::<u64>(),
            arr(),
            arr(),
            arr(),
            any::<bool>(),
            any::<bool>()
        )
            .prop_map(
                |(time_us, positions, velocities, operator_torque, amplifiers, read)| {
                    Message::LeaderState(LeaderState {
                        time_us,
                        echo_time_us: time_us / 2,
                        echo_delay_us: 7,
                        positions,
                        velocities,
                        operator_torque,
                        amplifiers,
                        read,
                    })
                }
            ),
        (
            any::<u64>(),
            arr(),
            arr(),
            arr(),
            any::<bool>(),
            any::<bool>()
        )
            .prop_map(
                |(echo_time_us, positions, perturbation, reaction_torque, amplifiers, read)| {
                    Message::FollowerState(FollowerState {
                        time_us: echo_time_us / 3,
                        echo_time_us,
                        echo_delay_us: 5,
                        positions,
                        perturbation,
                        reaction_torque,
                        amplifiers,
                        read,
                    })
                }
            ),
        Just(Message::SwitchOff),
    ]
}

fn server() -> Connection {
    let limits = Limits {
        position_min: [-1.0; 3],
        position_max: [1.0; 3],
        velocity_max: 1.0,
        operator_torque_max: 1.0,
        reaction_torque_max: 1.0,
        perturbation_max: 1.0,
    };
    let cfg = Config {
        role: Role::Leader,
        auth: AuthMode::Keyed,
        key: Some([1; 32]),
        identity: String::new(),
        allowed_identities: vec!["arm-1".into()],
        watchdog_us: 20_000,
        handshake_timeout_us: 2_000_000,
        max_rejected_streak: 3,
        max_invalid_streak: 3,
        limits,
        parameters: teleop_protocol::params::SessionParameters {
            period_us: 1000,
            joints: 3,
            watchdog_ms: 20,
            force_gain: [0.02; 3],
            target_inertia: [0.06; 3],
            target_damping: [0.8; 3],
            target_stiffness: [0.5; 3],
        },
    };
    Connection::server(cfg, [2; 32], 3, 0)
}

proptest! {
    #[test]
    fn round_trip(m in message()) {
        let mut buf = [0u8; 512];
        let bytes = m.encode(&mut buf).unwrap().to_vec();
        let back = Message::decode(&bytes).unwrap();
        // compare through the encoding: NaN != NaN
        let mut buf2 = [0u8; 512];
        prop_assert_eq!(back.encode(&mut buf2).unwrap().to_vec(), bytes);
    }

    #[test]
    fn arbitrary_bytes_never_panic(chunks in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..64), 0..16)) {
        let mut c = server();
        for (i, ch) in chunks.iter().enumerate() {
            c.handle_bytes(ch, i as u64);
            c.handle_timeout(i as u64);
        }
        while c.poll_event().is_some() {}
        prop_assert!(!c.is_authorised());
    }

    #[test]
    fn random_payloads_in_valid_frames_never_panic(payloads in prop::collection::vec(prop::collection::vec(any::<u8>(), 1..100), 0..8)) {
        let mut c = server();
        for p in payloads {
            c.handle_bytes(&teleop_protocol::frame::encode(&p), 0);
        }
        prop_assert!(!c.is_authorised());
    }
}
