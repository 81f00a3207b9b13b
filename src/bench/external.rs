//! `teleop bench --backend external`: what the `external` backend costs per
//! tick against `sim`, in the same run (`HARDWARE.md` §1 and §6).
//!
//! - **Driver round trip**: a command frame to a real `teleop mock-driver`
//!   process and its sensor frame back (the driver wakes, applies it,
//!   advances its plant by one period, answers), paced at the control
//!   period, against **what `sim` does in its place**: advancing the same
//!   plant by one period and reading it in the control thread. The
//!   difference of their p99s is the verdict (at most 20 µs).
//! - **The control thread's share**: the send and the non-blocking receive
//!   that `external` adds to each tick.
//! - **The two transports** the issue allows, between two threads of one
//!   process, paced the same way: a Unix datagram ping-pong (the waiter
//!   sleeps in `recv`) and a seqlock in shared memory (the waiter spins: a
//!   whole core per driver, which is why it is not the choice).

use super::Stat;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::os::unix::net::UnixDatagram;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_control::station::{FollowerHardware, LeaderHardware};
use teleop_runtime::config::SimConfig;
use teleop_runtime::hardware::frame::{COMMAND_BYTES, SENSOR_BYTES};
use teleop_runtime::hardware::{self, advance, External};
use teleop_runtime::stats::Histogram;

/// The budget of the issue: p99 added per tick (µs).
pub const BUDGET_US: f64 = 20.0;

/// One side's exchange against its in-process plant step.
#[derive(Debug, Clone, Serialize)]
pub struct SideCost {
    /// Command frame out → sensor frame back from the mock driver (µs).
    pub driver_round_trip_us: Stat,
    /// `sim`'s work in its place: one period of the plant and a read (µs).
    pub sim_step_us: Stat,
    /// The send and receive in the control thread (µs).
    pub exchange_us: Stat,
    /// p99 round trip minus p99 plant step (µs).
    pub added_p99_us: Option<f64>,
}

/// What `--backend external` adds to the report.
#[derive(Debug, Clone, Serialize)]
pub struct ExternalCost {
    /// The leader's device.
    pub leader: SideCost,
    /// The follower's arm.
    pub follower: SideCost,
    /// Unix datagram ping-pong between two threads, 48 then 88 bytes (µs).
    pub datagram_us: Stat,
    /// Seqlock ping-pong in shared memory, spinning waiter (µs).
    pub seqlock_us: Stat,
    /// Both sides' added p99 within [`BUDGET_US`].
    pub within_budget: bool,
    /// The daemon phase with both daemons on mock drivers.
    pub daemons: Option<(super::DaemonTiming, super::DaemonTiming)>,
}

fn paced(period: Duration, n: usize, mut f: impl FnMut()) {
    let mut next = Instant::now() + period;
    for _ in 0..n {
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        next += period;
        f();
    }
}

fn us(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e6
}

fn side(cfg: &SimConfig, leader: bool, seconds: f64, dir: &std::path::Path) -> Result<SideCost> {
    let mut cfg = cfg.clone();
    let _drivers = crate::mock_driver::Drivers::start(&mut cfg, dir)?;
    let sc = crate::demo::find_scenario(&cfg.leader_daemon.scenario)?;
    let hw = hardware::hardware_config(&cfg, leader);
    let mut ext = External::open(
        &hw.driver_socket,
        &hw.daemon_socket(),
        hardware::calibration(&cfg, leader)?,
        1000,
    )?;
    // This thread plays the daemon's control thread: the same scheduling,
    // or a SCHED_FIFO driver preempts it inside its own `send`.
    let _as_the_daemon = teleop_runtime::realtime::apply(&cfg.realtime, "bench-exchange");
    let period = Duration::from_secs_f64(cfg.period());
    let n = (seconds / period.as_secs_f64()).ceil() as usize;
    let (mut rtt, mut exchange, mut step) = (
        Histogram::default(),
        Histogram::default(),
        Histogram::default(),
    );
    let mut lost = 0usize;
    paced(period, n, || {
        let seq = ext.latest().driver_seq;
        let t = Instant::now();
        ext.write_si([0.0; 3]);
        let _ = ext.poll();
        exchange.record(us(t));
        // Wait for the answer without holding the core: this thread runs at
        // the driver's SCHED_FIFO priority, and a driver woken on this core
        // (the kernel wakes it beside its waker) would wait behind a spin
        // until the period ends; `sched_yield` lets it run at once.
        let until = t + period;
        while ext.latest().driver_seq == seq && Instant::now() < until {
            std::thread::yield_now();
            let _ = ext.poll();
        }
        if ext.latest().driver_seq == seq {
            lost += 1;
        } else {
            rtt.record(us(t));
        }
    });
    let h = cfg.period();
    if leader {
        let mut d = hardware::sim_leader(&cfg, &sc);
        paced(period, n, || {
            let t = Instant::now();
            advance(h, h, |s| d.step(s));
            std::hint::black_box(LeaderHardware::read(&mut d));
            step.record(us(t));
        });
    } else {
        let mut a = hardware::sim_follower(&cfg, &sc);
        paced(period, n, || {
            let t = Instant::now();
            advance(h, h, |s| a.step(s));
            std::hint::black_box(FollowerHardware::read(&mut a));
            step.record(us(t));
        });
    }
    if lost * 10 > n {
        bail!("the mock driver missed {lost} of {n} periods");
    }
    let (r, s) = (rtt.summary(), step.summary());
    Ok(SideCost {
        driver_round_trip_us: r.into(),
        sim_step_us: s.into(),
        exchange_us: exchange.summary().into(),
        added_p99_us: (r.count > 0).then_some(r.p99_us - s.p99_us),
    })
}

fn datagram(period: Duration, n: usize) -> Result<Histogram> {
    let (a, b) = UnixDatagram::pair()?;
    let echo = std::thread::spawn(move || {
        let mut buf = [0u8; 64];
        let reply = [0u8; SENSOR_BYTES];
        while let Ok(k) = b.recv(&mut buf) {
            if k == 1 || b.send(&reply).is_err() {
                break;
            }
        }
    });
    let (mut h, cmd, mut buf) = (Histogram::default(), [0u8; COMMAND_BYTES], [0u8; 128]);
    paced(period, n, || {
        let t = Instant::now();
        if a.send(&cmd).is_ok() && a.recv(&mut buf).is_ok() {
            h.record(us(t));
        }
    });
    // One byte tells the echo thread to end; without it, it would wait forever.
    a.send(&[0])
        .context("telling the datagram echo thread to stop")?;
    if echo.join().is_err() {
        bail!("the datagram echo thread panicked");
    }
    Ok(h)
}

/// A seqlock of `words` u64 values: odd sequence while written.
struct Seqlock {
    seq: AtomicU64,
    words: [AtomicU64; 11],
}

impl Seqlock {
    fn new() -> Self {
        Self {
            seq: AtomicU64::new(0),
            words: std::array::from_fn(|_| AtomicU64::new(0)),
        }
    }

    fn write(&self, v: u64, n: usize) {
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s + 1, Ordering::Relaxed);
        std::sync::atomic::fence(Ordering::Release);
        for w in &self.words[..n] {
            w.store(v, Ordering::Relaxed);
        }
        self.seq.store(s + 2, Ordering::Release);
    }

    /// Spin until the sequence passes `after`, then read consistently.
    fn read_after(&self, after: u64, n: usize, stop: &AtomicBool) -> Option<u64> {
        loop {
            let s = self.seq.load(Ordering::Acquire);
            if s > after && s.is_multiple_of(2) {
                let v = self.words[..n]
                    .iter()
                    .map(|w| w.load(Ordering::Relaxed))
                    .sum();
                std::sync::atomic::fence(Ordering::Acquire);
                if self.seq.load(Ordering::Relaxed) == s {
                    return Some(v);
                }
            }
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            std::hint::spin_loop();
        }
    }
}

fn seqlock(period: Duration, n: usize) -> Histogram {
    let command = Arc::new(Seqlock::new());
    let sensor = Arc::new(Seqlock::new());
    let stop = Arc::new(AtomicBool::new(false));
    let (c, s, st) = (command.clone(), sensor.clone(), stop.clone());
    let driver = std::thread::spawn(move || {
        let mut seen = 0;
        while c.read_after(seen, 6, &st).is_some() {
            seen = c.seq.load(Ordering::Acquire);
            s.write(seen, 11);
        }
    });
    let mut h = Histogram::default();
    let mut k = 0;
    paced(period, n, || {
        k += 1;
        let t = Instant::now();
        let before = sensor.seq.load(Ordering::Acquire);
        command.write(k, 6);
        if sensor
            .read_after(before, 11, &AtomicBool::new(false))
            .is_some()
        {
            h.record(us(t));
        }
    });
    stop.store(true, Ordering::Relaxed);
    let _ = driver.join();
    h
}

/// Measure both sides and both transports, `seconds` each.
///
/// # Errors
/// A mock driver that does not start or does not answer.
pub fn measure(cfg: &SimConfig, seconds: f64) -> Result<ExternalCost> {
    let dir = std::env::temp_dir().join(format!("teleop-bench-hw-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let result = (|| {
        // On threads of their own: their real-time set-up ends with them.
        let on_thread = |leader: bool| {
            std::thread::scope(|s| {
                s.spawn(|| side(cfg, leader, seconds, &dir))
                    .join()
                    .unwrap_or_else(|_| bail!("the measuring thread panicked"))
            })
        };
        let leader = on_thread(true)?;
        let follower = on_thread(false)?;
        let period = Duration::from_secs_f64(cfg.period());
        let n = (seconds / period.as_secs_f64()).ceil() as usize;
        let datagram_us = datagram(period, n)?.summary().into();
        let seqlock_us = seqlock(period, n).summary().into();
        let within_budget = [&leader, &follower]
            .iter()
            .all(|s| s.added_p99_us.is_some_and(|a| a <= BUDGET_US));
        Ok(ExternalCost {
            leader,
            follower,
            datagram_us,
            seqlock_us,
            within_budget,
            daemons: None,
        })
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result
}

impl ExternalCost {
    /// The table's rows.
    pub fn table(&self) -> String {
        let c = super::cell;
        let mut out = format!(
            "external backend (mock driver processes), per tick (µs)   {:>9}{:>9}{:>9}{:>9}\n",
            "p50", "p99", "p99.9", "max"
        );
        let row = |name: &str, s: &Stat| {
            format!(
                "  {name:<55}{:>9}{:>9}{:>9}{:>9}\n",
                c(s.p50),
                c(s.p99),
                c(s.p999),
                c(s.max)
            )
        };
        for (name, s) in [("leader", &self.leader), ("follower", &self.follower)] {
            out += &row(
                &format!("{name}: driver round trip"),
                &s.driver_round_trip_us,
            );
            out += &row(
                &format!("{name}: sim plant step in its place"),
                &s.sim_step_us,
            );
            out += &row(
                &format!("{name}: send + receive in the control thread"),
                &s.exchange_us,
            );
        }
        out += &row(
            "transport: Unix datagram ping-pong (sleeping waiter)",
            &self.datagram_us,
        );
        out += &row(
            "transport: shared-memory seqlock (spinning waiter)",
            &self.seqlock_us,
        );
        let added = |s: &SideCost| s.added_p99_us.map_or("—".into(), |a| format!("{a:.1}"));
        out += &format!(
            "added p99 (round trip − sim step): leader {} µs, follower {} µs: {} the {BUDGET_US} µs budget\n",
            added(&self.leader),
            added(&self.follower),
            if self.within_budget { "within" } else { "OVER" }
        );
        if let Some((l, f)) = &self.daemons {
            out += &format!(
                "daemons on mock drivers: lateness p99 leader {} / follower {} µs, period p99 {} / {} µs, link round trip p99 {} / {} µs\n",
                c(l.lateness_us.p99),
                c(f.lateness_us.p99),
                c(l.period_us.p99),
                c(f.period_us.p99),
                c(l.rtt_us.p99),
                c(f.rtt_us.p99)
            );
        }
        out
    }
}
