//! Issue 9's lossy-network variants in `teleop sim` (simulated time, the
//! link's seeded impairment model): the wave integral over 10 % loss with
//! reordering, and in bursts, stays bounded and passive, as its passivity
//! observers see it and as the two ports' true energies say.
//!
//! Before the energy-conserving filter got its playout buffer (see
//! `teleop_control::scheme::wave_integral`), the follower drifted into its
//! end-effector stop at 9 s on every seed here, and the port-split observer
//! read −2.1 J on the stiff wall with no loss at all while the channel was
//! passive. `cargo test --release --test lossy_passivity -- --ignored
//! --nocapture` prints the wider sweep the README quotes.

use teleop::config::SimConfig;
use teleop::scenario;
use teleop::sim::Setup;
use teleop_control::scheme::bilateral::Scheme;

/// One impaired link, both directions.
#[derive(Debug, Clone, Copy)]
struct Link {
    delay_ms: f64,
    loss: f64,
    burst: f64,
    /// Reordering by up to 3 ms of jitter (else 0.4 ms, in order).
    reorder: bool,
}

/// What a run saw: the lowest observed energy of each side (J), the
/// lowest net energy the two ports put in (J), and the fault, if any.
struct Seen {
    leader: f64,
    follower: f64,
    ports: f64,
    fault: Option<String>,
}

fn run(scheme: Scheme, scenario: &str, seed: u64, link: Link, seconds: f64) -> Seen {
    let mut cfg = SimConfig {
        scheme,
        ..SimConfig::default()
    };
    cfg.run.seed = seed;
    let l = &mut cfg.sim_link;
    l.leader_to_follower_ms = link.delay_ms;
    l.follower_to_leader_ms = link.delay_ms;
    l.loss = link.loss;
    l.burst = link.burst;
    l.reorder = link.reorder;
    l.jitter_ms = if link.reorder { 3.0 } else { 0.4 };
    let mut sc = scenario::find(scenario).expect("scenario");
    sc.duration = sc.duration.min(seconds);
    let setup = Setup::new(&cfg, &sc, "<test>").expect("setup");
    let mut seen = Seen {
        leader: 0.0,
        follower: 0.0,
        ports: 0.0,
        fault: None,
    };
    let r = setup.run_with(&sc, false, &mut |_, s| {
        seen.leader = seen.leader.min(s.channel.leader_observed);
        seen.follower = seen.follower.min(s.channel.follower_observed);
        seen.ports = seen.ports.min(s.channel.energy);
    });
    seen.fault = r.err().map(|f| f.to_string());
    seen
}

const REORDERING: Link = Link {
    delay_ms: 1.0,
    loss: 0.1,
    burst: 1.0,
    reorder: true,
};

/// The wave integral over `link` on `base-free`, each of `seeds` for
/// `seconds`: no fault, and neither observer nor the ports' true energy
/// below zero.
fn assert_bounded_and_passive(link: Link, seeds: std::ops::Range<u64>, seconds: f64) {
    for seed in seeds {
        let s = run(Scheme::WaveIntegral, "base-free", seed, link, seconds);
        assert_eq!(s.fault, None, "seed {seed}");
        for (what, e) in [
            ("leader observer", s.leader),
            ("follower observer", s.follower),
            ("ports", s.ports),
        ] {
            assert!(e >= -1e-9, "seed {seed}: {what} {e} J");
        }
    }
}

#[test]
fn wave_integral_stays_bounded_and_passive_with_loss_and_reordering() {
    assert_bounded_and_passive(REORDERING, 0..2, 20.0);
}

/// Gilbert-Elliott loss, 10 % in bursts of 10 on average: one burst in
/// eight outlasts the 20 ms playout. Before the playout grew over such a
/// burst (`teleop_control::scheme::wave_integral`) the end effector drifted
/// past its −12° stop at 12.6-16.6 s on all four seeds.
#[test]
fn wave_integral_stays_bounded_and_passive_through_loss_bursts() {
    let bursts = Link {
        delay_ms: 1.0,
        loss: 0.1,
        burst: 10.0,
        reorder: false,
    };
    assert_bounded_and_passive(bursts, 0..4, f64::INFINITY);
}

#[test]
fn the_wave_observers_read_the_channel_not_the_reflections() {
    // The stiff wall reflects the leader's own waves back to it; split by
    // the sign of the port power, that read −2.1 J with no loss at all.
    let exact = Link {
        delay_ms: 1.0,
        loss: 0.0,
        burst: 1.0,
        reorder: false,
    };
    let s = run(Scheme::WaveIntegral, "compare-stiff", 2, exact, 28.0);
    assert_eq!(s.fault, None);
    assert!(
        s.leader >= -1e-9 && s.follower >= -1e-9,
        "{} {}",
        s.leader,
        s.follower
    );
    assert!(s.ports >= -1e-9, "{}", s.ports);
}

/// The sweep behind the README's figures: schemes × links × seeds.
#[test]
#[ignore]
fn sweep() {
    let links = [
        (0.0, 1.0, false),
        (0.1, 1.0, false),
        (0.1, 1.0, true),
        (0.1, 10.0, false),
    ];
    for scheme in [Scheme::WaveIntegral, Scheme::Csm, Scheme::Wave] {
        for name in [
            "base-free",
            "compare-free",
            "compare-compliant",
            "compare-stiff",
        ] {
            for delay_ms in [1.0, 50.0] {
                for &(loss, burst, reorder) in &links {
                    let link = Link {
                        delay_ms,
                        loss,
                        burst,
                        reorder,
                    };
                    let (mut lowest, mut ports, mut faults) = (0.0f64, 0.0f64, Vec::new());
                    for seed in 0..4 {
                        let s = run(scheme, name, seed, link, f64::INFINITY);
                        lowest = lowest.min(s.leader).min(s.follower);
                        ports = ports.min(s.ports);
                        if let Some(f) = s.fault {
                            faults.push(format!("seed {seed}: {f}"));
                        }
                    }
                    println!(
                        "{scheme:?} {name} {delay_ms} ms, loss {loss} burst {burst} reorder {reorder}: lowest observed {lowest:.3e} J, ports {ports:.3} J, {} of 4 faulted {faults:?}",
                        faults.len()
                    );
                }
            }
        }
    }
}
