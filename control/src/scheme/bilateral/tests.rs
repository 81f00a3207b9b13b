//! Hand-derived cases of the two laws back to back, no network.

use super::*;
use crate::scheme::model_mediated::EstimatorSettings;
use crate::scheme::passivity::{PassivityLimits, PortEnergy};
use nalgebra::Vector1;

type V = Vector1<f64>;
const DT: f64 = 1e-3;

fn settings(scheme: Scheme) -> SchemeSettings<1> {
    SchemeSettings {
        scheme,
        force_gain: V::new(0.5),
        leader_velocity_filter: 0.002,
        follower_velocity_filter: 0.002,
        kp: V::new(200.0),
        kd: V::new(5.0),
        peb_form: PebVariant::Pd,
        remote_force: 1.0,
        local_force: 0.0,
        wave_impedance: V::new(5.0),
        master_cutoff: V::new(f64::INFINITY),
        slave_cutoff: V::new(f64::INFINITY),
        period: DT,
        playout: 0.005,
        estimator: EstimatorSettings {
            threshold: 1.0,
            forgetting: 0.999,
            max_stiffness: 1e4,
            max_stiffness_rate: 1e9,
            min_samples: 20,
        },
        passivity: PassivityLimits {
            tolerance: 1e-9,
            max_streak: 0,
        },
        passivity_controller: None,
    }
}

fn input(q: f64, tau_e: f64) -> FollowerInput<1> {
    FollowerInput {
        position: V::new(q),
        reaction_torque: V::new(tau_e),
        sensed_torque: None,
        dt: DT,
    }
}

fn torque(c: FollowerCommand<1>) -> f64 {
    match c {
        FollowerCommand::Torque(t) => t[0],
        FollowerCommand::Track(_) => panic!("expected a torque"),
    }
}

#[test]
fn impedance_reflects_the_held_reaction_torque_unchanged() {
    let mut l = LeaderLaw::new(settings(Scheme::TsmcspoImpedance), V::zeros()).unwrap();
    let mut p = Uplink::at_rest(V::zeros());
    p.index = 1;
    p.reaction_torque = V::new(0.1 + 0.2);
    l.receive(&p);
    match l.command(&V::zeros(), &V::zeros(), DT) {
        LeaderCommand::Impedance { reaction_torque } => {
            assert_eq!(reaction_torque[0].to_bits(), (0.1f64 + 0.2).to_bits());
        }
        LeaderCommand::Torque(_) => panic!("eq 38 expected"),
    }
    let mut f = FollowerLaw::new(settings(Scheme::TsmcspoImpedance), V::new(0.3)).unwrap();
    assert!(matches!(
        f.command(&input(0.0, 0.0)),
        FollowerCommand::Track(r) if r.position[0] == 0.3
    ));
}

#[test]
fn an_older_or_repeated_packet_is_not_held() {
    let mut f = FollowerLaw::new(settings(Scheme::Peb), V::zeros()).unwrap();
    let mut p = Downlink::at_rest(V::new(0.2));
    p.index = 5;
    f.receive(&p);
    let mut old = Downlink::at_rest(V::new(0.1));
    old.index = 4;
    f.receive(&old);
    assert_eq!(f.held().position[0], 0.2);
}

/// A new session's partner numbers its packets from 1 again (PROTOCOL.md
/// §2.1): after `new_session` its first packet is held, this side's own
/// index starts again, and the energies and observers are back at zero.
/// Without it the follower kept the old session's index 1000 and ignored
/// every new packet, tracking a stale pose.
#[test]
fn a_new_session_takes_the_new_partners_packets_from_index_1() {
    let mut f = FollowerLaw::new(settings(Scheme::TsmcspoImpedance), V::zeros()).unwrap();
    let mut l = LeaderLaw::new(settings(Scheme::TsmcspoImpedance), V::zeros()).unwrap();
    for k in 1..=1000u64 {
        let q = V::new(0.1 * (k as f64) * DT);
        let mut d = Downlink::at_rest(q);
        d.index = k;
        d.energy_in = 0.5;
        f.receive(&d);
        let up = f.packet(&q, Some(&V::new(0.1)), Some(&V::new(40.0)), DT);
        l.receive(&up);
    }
    assert_eq!(f.held().index, 1000);
    let e = f.port_energy();
    assert!(e.input + e.output > 0.1, "{e:?}");
    f.new_session();
    l.new_session();
    assert_eq!((f.held().index, l.held().index), (0, 0));
    assert_eq!(f.port_energy(), PortEnergy::default());
    assert_eq!(f.observer().available(), 0.0);
    let mut d = Downlink::at_rest(V::new(-0.3));
    d.index = 1;
    f.receive(&d);
    assert_eq!(f.held().position[0], -0.3, "the new session's first packet");
    let up = f.packet(&V::zeros(), Some(&V::zeros()), Some(&V::zeros()), DT);
    assert_eq!(up.index, 1, "this side numbers from 1 again");
}

/// Eq 1.3 of 001 through both laws: with equal gains, both ends at rest and
/// each holding the other's exact position, the leader renders `k_f` times
/// the opposite of the follower's torque.
#[test]
fn peb_torques_are_equal_and_opposite() {
    let (qm, qs) = (0.3, 0.1);
    let mut l = LeaderLaw::new(settings(Scheme::Peb), V::new(qs)).unwrap();
    let mut f = FollowerLaw::new(settings(Scheme::Peb), V::new(qm)).unwrap();
    for _ in 0..3 {
        let tm = match l.command(&V::new(qm), &V::zeros(), DT) {
            LeaderCommand::Torque(t) => t[0],
            LeaderCommand::Impedance { .. } => panic!(),
        };
        let ts = torque(f.command(&input(qs, 0.0)));
        assert!((tm / 0.5 + ts).abs() < 1e-12, "{tm} {ts}");
        assert!((ts - 200.0 * (qm - qs)).abs() < 1e-9);
        l.packet(&V::new(qm), None, &V::zeros(), DT);
        f.packet(&V::new(qs), None, None, DT);
    }
}

/// KFB reflects the sensor when one is fitted, and the slave is a spring
/// to the transmitted position (eq 4.1 at rest).
#[test]
fn kfb_reflects_the_sensor() {
    let mut f = FollowerLaw::new(settings(Scheme::Kfb), V::new(0.2)).unwrap();
    let mut i = input(0.1, 7.0);
    i.sensed_torque = Some(V::new(3.0));
    let t = torque(f.command(&i));
    assert!((t - 200.0 * 0.1).abs() < 1e-9);
    let up = f.packet(&V::new(0.1), None, None, DT);
    assert_eq!(up.reaction_torque[0], 3.0);
    let mut l = LeaderLaw::new(settings(Scheme::Kfb), V::zeros()).unwrap();
    l.receive(&Uplink { index: 1, ..up });
    match l.command(&V::zeros(), &V::zeros(), DT) {
        LeaderCommand::Torque(t) => assert_eq!(t[0], -0.5 * 3.0),
        LeaderCommand::Impedance { .. } => panic!(),
    }
}

/// The two wave laws back to back with a delay of `delay` ticks and
/// random-ish inputs: the channel's net energy never goes below zero (the
/// sum of both ports' outputs never exceeds their inputs), for plain waves
/// and the wave integral.
#[test]
fn wave_laws_keep_the_channel_passive_under_delay() {
    for scheme in [Scheme::Wave, Scheme::WaveIntegral, Scheme::Csm] {
        for delay in [1usize, 50, 200, 1000] {
            let mut l = LeaderLaw::new(settings(scheme), V::zeros()).unwrap();
            let mut f = FollowerLaw::new(settings(scheme), V::zeros()).unwrap();
            let (mut down, mut up) = (Vec::new(), Vec::new());
            let mut lowest = 0.0f64;
            for k in 0..3000 {
                let t = k as f64 * DT;
                let qm = 0.3 * (7.0 * t).sin() + 0.1 * (31.0 * t).sin();
                let qs = 0.2 * (3.0 * t).sin();
                if k >= delay {
                    l.receive(&up[k - delay]);
                    f.receive(&down[k - delay]);
                }
                l.command(&V::new(qm), &V::zeros(), DT);
                f.command(&input(qs, 0.0));
                down.push(l.packet(&V::new(qm), None, &V::zeros(), DT));
                up.push(f.packet(&V::new(qs), None, None, DT));
                let net = l.port_energy().net_input() + f.port_energy().net_input();
                lowest = lowest.min(net);
            }
            assert!(
                lowest >= -1e-3,
                "{scheme:?} {delay} ticks: channel energy down to {lowest} J"
            );
        }
    }
}

/// A deterministic generator for the tests' tick lateness and loss.
struct Lcg(u64);

impl Lcg {
    /// Uniform in [0, 1).
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// One side's tick clock as the daemons' pacer runs it (absolute deadlines,
/// resynchronised after a tick later than a period) with a seeded lateness,
/// and the step the controllers integrate, `controller_step` of the runtime
/// (the measured step clamped to 0.25-2 periods).
struct Clock {
    deadline: f64,
    last: Option<f64>,
}

impl Clock {
    /// The next tick's start (s) and the law's `dt` (s).
    fn tick(&mut self, rng: &mut Lcg) -> (f64, f64) {
        // Mostly tens of µs late; one tick in 50 a preemption of up to 2.5 ms.
        let mut late = 50e-6 * rng.next();
        if rng.next() < 0.02 {
            late += 2.5e-3 * rng.next();
        }
        let start = self.deadline + late;
        let elapsed = self.last.map_or(DT, |p| start - p);
        self.last = Some(start);
        if late > DT {
            self.deadline = start;
        }
        self.deadline += DT;
        (start, elapsed.clamp(0.25 * DT, 2.0 * DT))
    }
}

/// What the two wave laws' observers saw on their own clocks.
struct Timed {
    /// The lowest observed energy of either side (J).
    lowest: f64,
    /// The energy each side sent in its waves, the smaller (J).
    sent: f64,
}

/// The two wave laws on two independent clocks ([`Clock`]), `seconds` of
/// simulated time, a 2 ms link losing `loss` of the packets each way, the
/// leader moving and the follower held off its reference so that its PI
/// pushes a steady torque (large standing waves both ways).
fn timed_run(scheme: Scheme, seed: u64, loss: f64, seconds: f64) -> Timed {
    let mut l = LeaderLaw::new(settings(scheme), V::zeros()).unwrap();
    let mut f = FollowerLaw::new(settings(scheme), V::zeros()).unwrap();
    let mut rng = Lcg(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    let (mut lc, mut fc) = (
        Clock {
            deadline: DT,
            last: None,
        },
        Clock {
            deadline: DT + 0.3e-3,
            last: None,
        },
    );
    let (mut lt, mut ft) = (lc.tick(&mut rng), fc.tick(&mut rng));
    // Packets in flight: (arrival time, packet), in send order.
    let (mut down, mut up) = (
        std::collections::VecDeque::<(f64, Downlink<1>)>::new(),
        std::collections::VecDeque::<(f64, Uplink<1>)>::new(),
    );
    let delay = 2e-3;
    let mut lowest = 0.0f64;
    while lt.0.min(ft.0) < seconds {
        if lt.0 <= ft.0 {
            let (t, dt) = lt;
            while up.front().is_some_and(|(a, _)| *a <= t) {
                if let Some((_, p)) = up.pop_front() {
                    l.receive(&p);
                }
            }
            let qm = 0.3 * (2.0 * t).sin() + 0.05 * (13.0 * t).sin();
            l.command(&V::new(qm), &V::zeros(), dt);
            let p = l.packet(&V::new(qm), None, &V::zeros(), dt);
            if rng.next() >= loss {
                down.push_back((t + delay, p));
            }
            lowest = lowest.min(l.observer().lowest());
            lt = lc.tick(&mut rng);
        } else {
            let (t, dt) = ft;
            while down.front().is_some_and(|(a, _)| *a <= t) {
                if let Some((_, p)) = down.pop_front() {
                    f.receive(&p);
                }
            }
            let qs = 0.1 * (2.0 * t).sin();
            let mut i = input(qs, 0.0);
            i.dt = dt;
            f.command(&i);
            let p = f.packet(&V::new(qs), None, None, dt);
            if rng.next() >= loss {
                up.push_back((t + delay, p));
            }
            lowest = lowest.min(f.observer().lowest());
            ft = fc.tick(&mut rng);
        }
    }
    Timed {
        lowest,
        sent: l.observer().local().input.min(f.observer().local().input),
    }
}

/// CSM and the wave integral stay passive, as their observers see them,
/// when each side steps by its own measured tick (as the daemons do) rather
/// than in lockstep, with and without 10 % loss.
#[test]
fn lossy_wave_channels_stay_passive_on_two_jittering_clocks() {
    for scheme in [Scheme::Csm, Scheme::WaveIntegral] {
        for loss in [0.0, 0.1] {
            for seed in 0..3 {
                let r = timed_run(scheme, seed, loss, 20.0);
                assert!(r.sent > 1.0, "{scheme:?}: only {} J sent", r.sent);
                assert!(
                    r.lowest >= -1e-9,
                    "{scheme:?} loss {loss} seed {seed}: observed {} J of {} J sent",
                    r.lowest,
                    r.sent
                );
            }
        }
    }
}

/// The passivity observer's power takes the port's flow from its own 2 ms
/// derivative, not the law's velocity filter: with 001's 25 ms master
/// filter, a 6 Hz motion of the leader against a PEB coupling books the
/// energy in and out, `∫ τ q̇` of the true motion, within 10 % of the gross
/// flow (measured 8 % and 5 %, the 2 ms derivative's own lag; the law's
/// 25 ms rate booked 22 % too much in).
#[test]
fn the_port_books_the_true_flow_whatever_the_laws_velocity_filter() {
    let s = SchemeSettings {
        leader_velocity_filter: 0.025,
        ..settings(Scheme::Peb)
    };
    let mut l = LeaderLaw::new(s, V::zeros()).unwrap();
    let (amp, w) = (0.05, 2.0 * std::f64::consts::PI * 6.0);
    let mut truth = PortEnergy::default();
    for k in 0..2000 {
        let t = k as f64 * DT;
        let q = V::new(amp * (w * t).sin());
        let tau = match l.command(&q, &V::zeros(), DT) {
            LeaderCommand::Torque(t) => t[0] / 0.5,
            LeaderCommand::Impedance { .. } => panic!(),
        };
        l.packet(&q, None, &V::zeros(), DT);
        truth.add(tau * amp * w * (w * t).cos(), DT);
    }
    let booked = l.port_energy();
    let gross = truth.input + truth.output;
    assert!(truth.input > 1.0 && truth.output > 1.0, "{truth:?}");
    for (b, t) in [(booked.input, truth.input), (booked.output, truth.output)] {
        assert!(
            (b - t).abs() < 0.1 * gross,
            "booked {b} J, true {t} J of {gross} J"
        );
    }
}

/// Under `tsmcspo-impedance` the follower station runs no law command (it
/// tracks; `FollowerStation::step`), so its port's flow is taken when its
/// packet is made: a follower pressing
/// 50 N·m into a surface as it moves in and back out books the energy it
/// gave the environment and took back, within 10 % of `∫ τ̂_e q̇`. Before,
/// its port never saw the motion and booked 0 J both ways (the demo's
/// follower observer read 0.000 J in and out in contact).
#[test]
fn a_tracking_follower_books_its_port_energy_from_its_packets() {
    let mut f = FollowerLaw::new(settings(Scheme::TsmcspoImpedance), V::zeros()).unwrap();
    let (amp, w, tau) = (0.02, 2.0 * std::f64::consts::PI, 50.0);
    let mut truth = PortEnergy::default();
    for k in 0..1000 {
        let t = k as f64 * DT;
        let q = V::new(amp * (w * t).sin());
        // The station's path: no `command` under tracking (it would take
        // the port's reading itself), only the packet.
        let v = V::new(amp * w * (w * t).cos());
        f.packet(&q, Some(&v), Some(&V::new(tau)), DT);
        truth.add(tau * v[0], DT);
    }
    let booked = f.port_energy();
    assert!(truth.input > 1.0 && truth.output > 1.0, "{truth:?}");
    for (b, t) in [(booked.input, truth.input), (booked.output, truth.output)] {
        assert!((b - t).abs() < 0.1 * t, "booked {b} J, true {t} J");
    }
}
