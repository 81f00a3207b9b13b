//! Host stalls below the watchdog, and the controlled stop, in simulated
//! time: the daemons' two sides (the same `LeaderSim` / `FollowerSim` the
//! daemons run) play the demo's script over a zero-delay link, and now and
//! then the leader's loop, the follower's or both freeze, as a hypervisor
//! descheduling the VM does. The plants move on in real time during the
//! freeze; the controllers integrate the clamped step ([`controller_step`]).
//! Issue 7 asks that the leader's torque stay bounded across a 50 ms stall:
//! with the measured step unclamped, these runs drove link 2's leader motor
//! into its 20 N·m limit and faulted on the follower's velocity check within
//! 5-14 s (on the plant before issue 6). With the step clamped to two periods
//! the observers still met a late tick's measurement having predicted over
//! only one period, and read the gap's motion as a perturbation: on the
//! honest plant of issue 6 a follower freeze kicked `τ̂_e` and through it the
//! leader's link 2 to 286.6°/s after 2.86 s, so these runs had to use the
//! datasheet plant. The observers now predict over the whole gap
//! (`teleop_control::spo::Spo::propagate`), and the runs use the default
//! plant over the whole script, contact included.

use std::sync::OnceLock;
use teleop_control::impedance::ImpedanceFeedforward;
use teleop_runtime::config::SimConfig;
use teleop_runtime::node::{controller_step, Mode, Side, TickInput};
use teleop_runtime::scenario;
use teleop_runtime::sides::{FollowerSim, LeaderSim};

const PERIOD: f64 = 1e-3;

/// Outcome of one run.
#[derive(Debug, Default)]
struct Outcome {
    /// Largest |follower − leader| per joint (deg).
    max_error_deg: [f64; 3],
    /// Largest |leader motor command| per joint (N·m).
    max_leader_torque: [f64; 3],
    /// Fault, with the simulated time (s).
    fault: Option<(f64, String)>,
}

/// Which control loops a freeze stops.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Frozen {
    Both,
    Leader,
    Follower,
}

fn input(now: f64, elapsed: f64) -> TickInput {
    TickInput {
        mode: Mode::Teleoperate,
        flags: (true, true),
        now_us: (now * 1e6) as u64,
        dt: controller_step(elapsed, PERIOD),
        elapsed,
    }
}

/// The default (honest) plant of issue 6, with every sensor effect on.
fn config() -> SimConfig {
    SimConfig::default()
}

/// Run `seconds` of ee-contact; `stall(k)` gives which loops freeze before
/// tick k, and for how long (s).
fn run(seconds: f64, stall: impl Fn(u64) -> (Frozen, f64)) -> Outcome {
    let cfg = config();
    let sc = scenario::find("ee-contact").unwrap();
    let mut leader = LeaderSim::new(&cfg, &sc, "<test>").unwrap();
    let mut follower = FollowerSim::new(&cfg, &sc, "<test>").unwrap();
    leader.set_amplifiers(true);
    follower.set_amplifiers(true);
    leader.set_teleoperation(true);
    follower.set_teleoperation(true);
    let mut out = Outcome::default();
    let mut f_state = None;
    let mut now = 0.0;
    let mut l_state = None;
    'run: for k in 0..(seconds / PERIOD) as u64 {
        let (frozen, freeze) = stall(k);
        // The side that runs on during the other's freeze ticks on stale data.
        let n = (freeze / PERIOD).round() as u64;
        for _ in 0..n {
            now += PERIOD;
            let r = match frozen {
                Frozen::Leader => follower
                    .tick(l_state.as_ref(), input(now, PERIOD))
                    .map(|f| f_state = Some(f)),
                Frozen::Follower => leader
                    .tick(f_state.as_ref(), input(now, PERIOD))
                    .map(|l| l_state = Some(l)),
                Frozen::Both => Ok(()),
            };
            if let Err(f) = r {
                out.fault = Some((now, format!("{frozen:?} frozen, other side: {f}")));
                break 'run;
            }
        }
        if frozen == Frozen::Both {
            now += freeze;
        }
        now += PERIOD;
        let own = |f: Frozen| {
            if frozen == f || frozen == Frozen::Both {
                PERIOD + freeze
            } else {
                PERIOD
            }
        };
        match leader.tick(f_state.as_ref(), input(now, own(Frozen::Leader))) {
            Ok(l) => l_state = Some(l),
            Err(f) => {
                out.fault = Some((now, format!("leader: {f}")));
                break;
            }
        };
        match follower.tick(l_state.as_ref(), input(now, own(Frozen::Follower))) {
            Ok(f) => f_state = Some(f),
            Err(f) => {
                out.fault = Some((now, format!("follower: {f}")));
                break;
            }
        }
        let (lj, fj) = (leader.joints(), follower.joints());
        for j in 0..3 {
            let e = (fj.positions[j] - lj.positions[j]).to_degrees().abs();
            out.max_error_deg[j] = out.max_error_deg[j].max(e);
            out.max_leader_torque[j] = out.max_leader_torque[j].max(lj.command[j].abs());
        }
    }
    out
}

/// A 50 ms freeze every 1.37 s over the whole script, of `frozen`, against
/// the same script without one.
fn check(frozen: Frozen) {
    static CALM: OnceLock<Outcome> = OnceLock::new();
    // the calm run plays the whole script: the contact sets the largest torque
    let calm = CALM.get_or_init(|| run(140.0, |_| (Frozen::Both, 0.0)));
    let s = run(140.0, |k| {
        (frozen, if k % 1370 == 1369 { 0.05 } else { 0.0 })
    });
    println!("no stalls: {calm:?}\n{frozen:?} frozen 50 ms every 1.37 s: {s:?}");
    assert_eq!(s.fault, None, "a stall below the watchdog must not fault");
    // Measured on the default plant: at most 0.87 deg (the base, catching up
    // after a freeze of both loops); without stalls 0.75 deg.
    for (j, limit) in [(0, 2.0), (1, 2.0), (2, 2.0)] {
        assert!(
            s.max_error_deg[j] <= limit,
            "joint {j}: the follower strays {:.2} deg from the leader (limit {limit})",
            s.max_error_deg[j]
        );
    }
    // The operator feels no spike: no leader motor torque beyond the largest
    // the script asks for without stalls (the end effector in contact).
    let calm_peak = calm.max_leader_torque.iter().copied().fold(0.0, f64::max);
    for j in 0..3 {
        assert!(
            s.max_leader_torque[j] <= 1.05 * calm_peak,
            "joint {j}: leader torque {:.2} N·m across stalls, {calm_peak:.2} N·m without",
            s.max_leader_torque[j]
        );
    }
}

/// A deterministic stream of short freezes like a loaded VM's stolen time
/// (`teleop bench` measured 24-38 % steal on these hosts under builds): on
/// average every `every` ticks a freeze of 2-20 ms, of either loop or both.
fn steal(k: u64, every: u64) -> (Frozen, f64) {
    // SplitMix64 of the tick index: the same stream every run
    let mut z = k.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    if !z.is_multiple_of(every) {
        return (Frozen::Both, 0.0);
    }
    let which = [Frozen::Both, Frozen::Leader, Frozen::Follower][((z >> 20) % 3) as usize];
    (which, 0.002 + 0.018 * ((z >> 32) as f64 / u32::MAX as f64))
}

#[test]
fn dense_short_freezes_as_on_a_loaded_vm_do_not_fault() {
    for every in [100, 40] {
        let s = run(140.0, |k| steal(k, every));
        println!("a 2-20 ms freeze every {every} ticks on average: {s:?}");
        assert_eq!(s.fault, None, "freezes below the watchdog must not fault");
        // Measured: at most 0.41 deg (every 40 ticks, about 22 % of the time
        // frozen); 0.32 deg at every 100.
        for j in 0..3 {
            assert!(
                s.max_error_deg[j] <= 1.0,
                "joint {j}: the follower strays {:.2} deg from the leader",
                s.max_error_deg[j]
            );
        }
    }
}

#[test]
fn a_50_ms_freeze_of_both_loops_moves_neither_arm_away() {
    check(Frozen::Both);
}

#[test]
fn a_50_ms_freeze_of_the_leader_moves_neither_arm_away() {
    check(Frozen::Leader);
}

#[test]
fn a_50_ms_freeze_of_the_follower_moves_neither_arm_away() {
    check(Frozen::Follower);
}

/// The follower's category-1 stop (hold the pose under control, partner
/// gone) at points of the script: at start, in free motion, and pressed
/// against the wall, under both feed-forwards. Before the hold dropped the
/// feed-forward, the target impedance of eq 41 (`corrected`) kept
/// −k_f τ̂_e / J_d in the reference with τ_h gone: from 30 s of free motion the
/// end effector went to −12.15° within 300 ms, past its travel (the soak's
/// "−12.17°" failure), and in contact it was flung 45° off the wall.
#[test]
fn the_controlled_stop_holds_the_pose_in_free_motion_and_in_contact() {
    for feedforward in [
        ImpedanceFeedforward::LeaderRate,
        ImpedanceFeedforward::Corrected,
    ] {
        let mut cfg = SimConfig::default();
        cfg.follower.feedforward = feedforward;
        hold_at(&cfg, &[0.6, 30.0, 100.0]);
    }
}

fn hold_at(cfg: &SimConfig, times: &[f64]) {
    let sc = scenario::find("ee-contact").unwrap();
    for &t_hold in times {
        let mut leader = LeaderSim::new(cfg, &sc, "<test>").unwrap();
        let mut follower = FollowerSim::new(cfg, &sc, "<test>").unwrap();
        leader.set_amplifiers(true);
        follower.set_amplifiers(true);
        leader.set_teleoperation(true);
        follower.set_teleoperation(true);
        let mut f_state = None;
        let (mut now, mut held, mut moved) = (0.0, None, [0.0f64; 3]);
        while now < t_hold + 0.3 {
            now += PERIOD;
            let mut i = input(now, PERIOD);
            if now < t_hold {
                let l = leader.tick(f_state.as_ref(), i).unwrap();
                f_state = Some(follower.tick(Some(&l), i).unwrap());
                continue;
            }
            i.mode = Mode::Hold;
            let h = *held.get_or_insert(follower.joints().positions);
            if let Err(f) = follower.tick(None, i) {
                panic!("hold from {t_hold} s faulted: {f}");
            }
            let p = follower.joints().positions;
            for j in 0..3 {
                moved[j] = moved[j].max((p[j] - h[j]).to_degrees().abs());
            }
        }
        println!(
            "{:?}: controlled stop from script time {t_hold} s moved {moved:.3?} deg in 300 ms",
            cfg.follower.feedforward
        );
        assert!(
            moved.iter().all(|&m| m < 0.5),
            "the hold from {t_hold} s moved {moved:?} deg"
        );
    }
}
