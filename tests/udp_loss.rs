//! The loss experiment of issue 9 through the real daemons on loopback:
//! CSM and wave-integral with `link.transport = "udp"` through `teleop
//! netem` with 10 % random loss each way, on one session, while energy
//! flows; both channels stay passive (their passivity observers' lowest
//! energy is never below its start); the same loss over TCP is printed as
//! the baseline.

mod support;

use std::time::{Duration, Instant};
use support::*;

const LEADER: &str = env!("CARGO_BIN_EXE_leader");
const FOLLOWER: &str = env!("CARGO_BIN_EXE_follower");

/// What one lossy run measured.
struct Lossy {
    /// The lowest energy either passivity observer saw (J).
    lowest: f64,
    /// The largest energy either side's device put into the channel (J).
    input: f64,
    /// The fraction of datagrams netem lost.
    lost: f64,
    /// The leader's skipped datagram nonces.
    skipped: u64,
}

/// Teleoperate `scheme` through netem with 10 % loss each way for `secs`.
fn lossy_run(scheme: &str, secs: f64) -> Lossy {
    let (dir, net) = (Dir::new(&format!("udp-loss-{scheme}")), Net::new());
    let keys = dir.keys();
    let (_rt, proxy) = netem(net.link, 10.0);
    let port = proxy.local_addr.port();
    let cfg = udp_config(&net, &keys, port, scheme, "base-free");
    let leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    start_teleoperation(&net);
    let t = Instant::now();
    let (mut lowest, mut input) = (f64::INFINITY, 0f64);
    while t.elapsed().as_secs_f64() < secs {
        for op in [net.leader_op, net.follower_op] {
            let s = status(op).unwrap();
            assert_eq!(
                s["teleoperating"],
                true,
                "{scheme}: teleoperation ended: {s}\n{}\n{}",
                leader.log_text(),
                follower.log_text()
            );
            let p = &s["joints"]["passivity"];
            lowest = lowest.min(p["lowest_j"].as_f64().expect("passivity in /status"));
            input = input.max(p["input_j"].as_f64().unwrap_or(0.0));
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let n = proxy.stats();
    let lost =
        (n.forward.lost + n.backward.lost) as f64 / (n.forward.sent + n.backward.sent) as f64;
    let ls = stats(net.leader_op);
    let skipped = count(&ls, "skipped");
    assert_eq!(
        count(&ls, "sessions"),
        1,
        "{scheme}: the session was re-established: {ls}"
    );
    drop((leader, follower));
    Lossy {
        lowest,
        input,
        lost,
        skipped,
    }
}

/// CSM and the wave integral keep the channel passive with 10 % loss:
/// asserted for both.
///
/// In a fresh-clone CI run on 2026-12-20 the wave integral's observed energy
/// had reached −8.18 J: its observer split the port power by sign and read
/// reflections of its own waves as the partner's, and its filter chased
/// integral gaps it could not pay for (`tests/lossy_passivity.rs` reproduces
/// both in simulated time). The wave schemes now observe the waves
/// themselves and the filter plays out 20 ms behind the newest sample
/// (`teleop_control::scheme::wave_integral`).
///
/// CSM read −2.3 mJ here once: its samples counted energy as `Σu²`, true
/// only if every sample lasts one period on both sides, and each daemon
/// steps by its own measured tick (0.25-2 periods, `controller_step`), so a
/// sample sent over a short tick and played over a long one delivered more
/// than it carried (reproduced on two seeded pacers in simulated time by
/// `teleop_control`'s `lossy_wave_channels_stay_passive_on_two_jittering_clocks`).
/// Each CSM sample now stands for one period whatever the ticks
/// (`teleop_control::scheme::csm`).
#[test]
fn csm_and_wave_integral_stay_passive_over_udp_with_10_percent_loss() {
    let _g = serial();
    for scheme in ["csm", "wave-integral"] {
        let r = lossy_run(scheme, 8.0);
        println!(
            "{scheme}: 8 s through netem --udp --loss-pct 10: netem lost {:.1} % of the datagrams, the leader skipped {} nonces; energy put in up to {:.3e} J, lowest observed channel energy {:.3e} J",
            r.lost * 100.0,
            r.skipped,
            r.input,
            r.lowest
        );
        assert!((0.07..0.13).contains(&r.lost), "{scheme}: lost {}", r.lost);
        assert!(r.skipped > 100, "{scheme}: no loss seen by the leader");
        assert!(
            r.input > 0.0,
            "{scheme}: no energy flowed: nothing was tested"
        );
        assert!(
            r.lowest >= -1e-9,
            "{scheme}: channel energy {} J < 0",
            r.lowest
        );
    }
    tcp_baseline("csm", 8.0);
}

/// The same loss with `link.transport = "tcp"` through netem's TCP model (a
/// lost chunk arrives after a 200 ms retransmission, everything behind it
/// waits): printed for comparison, not asserted (it is the baseline).
fn tcp_baseline(scheme: &str, secs: f64) {
    let (dir, net) = (Dir::new("udp-loss-tcp"), Net::new());
    let keys = dir.keys();
    let (_rt, proxy) = netem_with(net.link, 10.0, false);
    let port = proxy.local_addr.port();
    let cfg = format!(
        "scheme = \"{scheme}\"\n{}",
        config(&net, &keys, port, "").replace("scenario = \"ee-free\"", "scenario = \"base-free\"")
    );
    let leader = Proc::spawn(LEADER, &dir, "leader", &cfg);
    let follower = Proc::spawn(FOLLOWER, &dir, "follower", &cfg);
    let t = Instant::now();
    let (mut green_polls, mut polls) = (0u32, 0u32);
    while t.elapsed().as_secs_f64() < secs {
        if let Some(s) = status(net.leader_op) {
            polls += 1;
            green_polls += u32::from(s["link"] == "green");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let s = status(net.leader_op).unwrap();
    println!(
        "baseline {scheme} over TCP, the same 10 % loss, {secs} s: {} sessions, the link green in {green_polls} of {polls} polls, last fault: {}",
        count(&s["link_stats"], "sessions"),
        s["fault"]["cause"]
    );
    drop((leader, follower));
}
