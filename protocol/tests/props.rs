//! Property tests: encode/decode round trips, and a short run of the fuzzing
//! harness over the frame decoder and both sides' state machines
//! (`PROPTEST_CASES` × 64 inputs; the long run is `examples/fuzz.rs`).

mod common;

use proptest::prelude::*;
use teleop_protocol::message::{AuthMode, NoiseBytes, Role};
use teleop_protocol::{CloseCode, FollowerState, LeaderState, Message};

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
        prop::collection::vec(any::<u8>(), 0..200).prop_map(|b| Message::Handshake {
            noise: NoiseBytes(b)
        }),
        "[A-Za-z0-9._-]{1,64}".prop_map(|name| Message::Identity { name }),
        any::<u64>().prop_map(|challenge| Message::Puzzle { challenge }),
        any::<u64>().prop_map(|answer| Message::PuzzleAnswer { answer }),
        (0u8..11).prop_map(|c| Message::Close {
            code: CloseCode::from_u8(c).unwrap()
        }),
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
                        scheme: teleop_protocol::SchemeData {
                            index: time_us,
                            wave: velocities,
                            wave_energy: operator_torque,
                            energy_in: positions[0],
                            ..Default::default()
                        },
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
                        scheme: teleop_protocol::SchemeData {
                            index: echo_time_us,
                            velocity: perturbation,
                            contact_stiffness: reaction_torque,
                            contact_surface: positions,
                            contact_side: [-1, 0, 1],
                            ..Default::default()
                        },
                    })
                }
            ),
        Just(Message::SwitchOff),
    ]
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
    fn the_fuzzing_harness_finds_no_panic_and_no_broken_invariant(seed in any::<u64>()) {
        let mut f = common::fuzz::Fuzzer::new(seed);
        for _ in 0..64 {
            if let Err(e) = f.case() {
                prop_assert!(false, "seed {}: {}", seed, e);
            }
        }
    }
}
