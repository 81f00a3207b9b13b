//! `teleop bench`: the daemons' control-loop and link timing against a bare
//! reference measured in the same run, under the same `[realtime]` set-up.
//!
//! Two phases of `seconds` each, back to back in one process:
//! 1. **Reference**, bare std threads: a 1 kHz loop on absolute deadlines
//!    (`clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`) that measures its
//!    lateness and period, and a paced 32-byte TCP echo on loopback (the client
//!    sends every period from its own absolute-deadline loop, a server thread
//!    echoes, the client measures the round trip).
//! 2. **Daemons**: a leader and a follower on loopback with a fresh key,
//!    teleoperating (`ee-contact`); their loop statistics and link round
//!    trips come from their `/status` reports. The bench measures stalls
//!    rather than acting on them: the link watchdog, the single-stall limit
//!    and the miss streak are widened to 1 s / 1 s / 10000, and a fault that
//!    still stops teleoperation is reported, not fatal.
//!
//! Back to back rather than concurrently: on a 2-core host the two would
//! compete for the same cores (two daemon control threads, their network
//! threads and the reference's three threads), and each would measure the
//! other's interference. Each phase gets the machine alone; the price is
//! that background load may differ between the phases.
//!
//! `--record` adds [`recording_cost`]: interleaved rounds of daemon phases
//! without and with recording, compared by their median.
//!
//! Every statistic comes from [`teleop_runtime::stats::Histogram`]
//! (hdrhistogram, 3 significant digits). Before both phases, [`crypto`]
//! measures the link's encryption and authentication per frame.

use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::path::Path;
use std::time::{Duration, Instant};
use teleop_protocol::safety::Refused;
use teleop_protocol::safety::Side;
use teleop_runtime::bridge::{OperatorCommand, StatusReport};
use teleop_runtime::config::{Scheduling, SimConfig};
use teleop_runtime::daemon::{self, Hooks, Running};
use teleop_runtime::record::{self, Recorder, SessionInfo, Source};
use teleop_runtime::stats::Summary;

pub mod crypto;
pub mod external;
pub mod recording_cost;
mod reference;
use reference::reference;

/// Bytes per echo message.
const ECHO_BYTES: usize = 32;

/// Bench settings.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Length of each phase (s).
    pub seconds: f64,
    /// Configuration of both the daemons and the reference (`[realtime]`,
    /// `run.period_ms`); network addresses are replaced by loopback ones.
    pub config: SimConfig,
    /// Rounds of the recording's cost ([`record`]): after the daemon phase,
    /// this many pairs of phases without and with both daemons recording
    /// (into a temporary MCAP file); 0 = none.
    pub record_rounds: usize,
    /// `--backend external`: also measure the `external` backend against
    /// `sim` ([`external`]) and run the daemon phase again on mock drivers.
    pub external: bool,
}

/// p50, p99, p99.9 and max (µs); all `null` when there were no samples.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Stat {
    /// Median (µs).
    pub p50: Option<f64>,
    /// 99th percentile (µs).
    pub p99: Option<f64>,
    /// 99.9th percentile (µs).
    pub p999: Option<f64>,
    /// Maximum (µs).
    pub max: Option<f64>,
}

impl From<Summary> for Stat {
    fn from(s: Summary) -> Self {
        if s.count == 0 {
            return Self::default();
        }
        Self {
            p50: Some(s.p50_us),
            p99: Some(s.p99_us),
            p999: Some(s.p999_us),
            max: Some(s.max_us),
        }
    }
}

/// One daemon's timing.
#[derive(Debug, Clone, Serialize)]
pub struct DaemonTiming {
    /// Control-loop lateness after the absolute deadline (µs).
    pub lateness_us: Stat,
    /// Control-loop period (µs).
    pub period_us: Stat,
    /// Link round trip as the daemon measures it (µs).
    pub rtt_us: Stat,
}

/// The reference's timing.
#[derive(Debug, Clone, Serialize)]
pub struct ReferenceTiming {
    /// Loop lateness after the absolute deadline (µs).
    pub lateness_us: Stat,
    /// Paced 32-byte TCP echo round trip (µs).
    pub rtt_us: Stat,
    /// Loop period (µs); in the table, not in the JSON.
    #[serde(skip)]
    pub period_us: Stat,
}

/// What `teleop bench` reports (`--json` prints exactly this).
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Length of each phase (s).
    pub seconds: f64,
    /// Scheduling in effect on every loop thread: `"fifo"`, else `"other"`.
    pub realtime: &'static str,
    /// The leader daemon.
    pub leader: DaemonTiming,
    /// The follower daemon.
    pub follower: DaemonTiming,
    /// The bare reference.
    pub reference: ReferenceTiming,
    /// The link's cryptography per state frame.
    pub crypto: crypto::CryptoTiming,
    /// `--record`: the recording's cost, in interleaved rounds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recorded: Option<recording_cost::Recorded>,
    /// `--backend external`: its cost against `sim`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub external: Option<external::ExternalCost>,
}

async fn wait_for(what: &str, secs: f64, mut cond: impl FnMut() -> bool) -> Result<()> {
    let until = Instant::now() + Duration::from_secs_f64(secs);
    while !cond() {
        if Instant::now() > until {
            bail!("timed out waiting for {what}");
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    Ok(())
}

async fn command(d: &Running, side: &str, c: OperatorCommand) -> Result<()> {
    // The follower learns of the leader's Read from its next state frame: retry that refusal.
    let until = Instant::now() + Duration::from_secs(5);
    loop {
        let r = d.operator.command(c).await;
        // Also give again one that waited too long for a stalled loop.
        let waiting = [Refused::LeaderNotReading, Refused::Expired]
            .iter()
            .any(|w| r.error.as_deref() == Some(&w.to_string()));
        if r.ok {
            return Ok(());
        }
        if !waiting || Instant::now() > until {
            bail!("{side}: {c:?} refused: {}", r.error.unwrap_or_default());
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn timing(s: &StatusReport) -> DaemonTiming {
    DaemonTiming {
        lateness_us: s.control_loop.lateness.into(),
        period_us: s.control_loop.period.into(),
        rtt_us: s.link_stats.rtt.into(),
    }
}

/// What the daemon phase returns: both `/status` reports at the end, and the
/// faults that stopped teleoperation during it.
type DaemonPhase = (StatusReport, StatusReport, Vec<String>);

/// Both daemons teleoperating for `seconds`; with `record`, both record into that file.
async fn daemons(cfg: &SimConfig, seconds: f64, record: Option<&Path>) -> Result<DaemonPhase> {
    let dir = std::env::temp_dir().join(format!("teleop-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut cfg = cfg.clone();
    teleop_runtime::keyfile::throwaway_pair(&mut cfg, &dir)?;
    cfg.leader_daemon.listen = "127.0.0.1:0".into();
    cfg.leader_daemon.operator = "127.0.0.1:0".into();
    cfg.follower_daemon.operator = "127.0.0.1:0".into();
    // Measure stalls, do not act on them.
    cfg.link.watchdog_ms = Some(1000.0);
    cfg.realtime.max_stall_ms = Some(1000.0);
    cfg.realtime.max_miss_streak = 10_000;
    cfg.validate("<bench>")?;
    let result = async {
        let file = record.map(Recorder::create).transpose()?;
        let ((ltx, lrx), (ftx, frx)) = (record::ring(), record::ring());
        let hooks = |tx| Hooks {
            record: record.map(|_| tx),
        };
        let leader = daemon::start_leader_with(&cfg, "<bench>", hooks(ltx)).await?;
        cfg.follower_daemon.connect = leader.link_addr.context("leader address")?.to_string();
        let follower = daemon::start_follower_with(&cfg, "<bench>", hooks(ftx)).await?;
        let recorder = match (file, record) {
            (Some(f), Some(path)) => {
                let source = |side, records, d: &Running| Source {
                    side,
                    records,
                    link: Some(d.link_stats.clone()),
                    session: SessionInfo::new(&cfg, side, "real", d.epoch_unix_ns),
                };
                Some(Recorder::start(
                    f,
                    path,
                    vec![
                        source(Side::Leader, lrx, &leader),
                        source(Side::Follower, frx, &follower),
                    ],
                )?)
            }
            _ => None,
        };
        let run = async {
            wait_for("the link", 10.0, || {
                leader.status().link && follower.status().link
            })
            .await?;
            command(&leader, "leader", OperatorCommand::SwitchOn).await?;
            command(&follower, "follower", OperatorCommand::SwitchOn).await?;
            command(&leader, "leader", OperatorCommand::Read).await?;
            command(&follower, "follower", OperatorCommand::Read).await?;
            wait_for("teleoperation", 5.0, || {
                leader.status().teleoperating && follower.status().teleoperating
            })
            .await?;
            let end = Instant::now() + Duration::from_secs_f64(seconds);
            let mut stopped = false;
            while Instant::now() < end {
                tokio::time::sleep(Duration::from_millis(50)).await;
                let (l, f) = (leader.status(), follower.status());
                stopped |= !(l.teleoperating && f.teleoperating);
            }
            let (l, f) = (leader.operator.report(), follower.operator.report());
            let faults = if stopped {
                [&l, &f]
                    .iter()
                    .map(|s| {
                        let cause = s.fault.as_ref().map_or("none latched".into(), |f| {
                            format!("{} at {:.3} s", f.cause, f.at_s)
                        });
                        format!("{}: {cause}", s.side)
                    })
                    .collect()
            } else {
                Vec::new()
            };
            Ok((l, f, faults))
        }
        .await;
        leader.stop();
        leader.wait().await;
        follower.stop();
        follower.wait().await;
        if let Some(r) = recorder {
            tokio::task::spawn_blocking(move || r.finish()).await??;
        }
        run
    }
    .await;
    let _ = std::fs::remove_dir_all(&dir);
    result
}

/// Run the reference, then the daemons, and report both.
///
/// Must be called outside the tokio runtime `rt` (the reference runs on plain threads).
///
/// # Errors
/// A thread or socket error in the reference, a daemon that does not start,
/// a refused operator command, or a fault that stops teleoperation.
pub fn run(rt: &tokio::runtime::Runtime, opts: &BenchOptions) -> Result<BenchReport> {
    let crypto = crypto::measure()?;
    eprintln!(
        "reference: bare threads, 1 kHz absolute-deadline loop and paced 32-byte TCP echo, {} s",
        opts.seconds
    );
    let steal = Steal::start();
    let r = reference(&opts.config, opts.seconds)?;
    let steal_reference = steal.percent();
    eprintln!(
        "daemons: leader and follower on 127.0.0.1 teleoperating, {} s",
        opts.seconds
    );
    let steal = Steal::start();
    let (l, f, faults) = rt.block_on(daemons(&opts.config, opts.seconds, None))?;
    let steal_daemons = steal.percent();
    let recorded = if opts.record_rounds > 0 {
        let path = std::env::temp_dir().join(format!("teleop-bench-{}.mcap", std::process::id()));
        eprintln!("recording's cost: into {}", path.display());
        Some(recording_cost::measure(
            opts.record_rounds,
            opts.seconds,
            &path,
            |rec| rt.block_on(daemons(&opts.config, opts.seconds, rec)),
        )?)
    } else {
        None
    };
    let external = if opts.external {
        eprintln!("external backend: mock-driver round trips against the sim plant step, then the daemons on mock drivers, {} s", opts.seconds);
        let mut cost = external::measure(&opts.config, opts.seconds)?;
        let dir = std::env::temp_dir().join(format!("teleop-bench-drivers-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let mut cfg = opts.config.clone();
        let phase = crate::mock_driver::Drivers::start(&mut cfg, &dir).and_then(|drivers| {
            let r = rt.block_on(daemons(&cfg, opts.seconds, None));
            drop(drivers);
            r
        });
        let _ = std::fs::remove_dir_all(&dir);
        let (el, ef, efaults) = phase?;
        for why in &efaults {
            eprintln!("warning: teleoperation on mock drivers stopped: {why}");
        }
        cost.daemons = Some((timing(&el), timing(&ef)));
        Some(cost)
    } else {
        None
    };
    let mut applied = r.applied.clone();
    for s in [&l, &f] {
        if let Some(rt) = &s.realtime {
            applied.push(rt.control.clone());
            applied.extend(rt.network.clone());
        }
    }
    for a in &applied {
        eprintln!("  {:<16} {}", a.thread, a.describe());
        for why in &a.failed {
            eprintln!("  {:<16} refused: {why}", "");
        }
    }
    let fifo = applied.iter().all(|a| a.scheduling == Scheduling::Fifo);
    if opts.config.realtime.wants_fifo() && !fifo {
        eprintln!("warning: SCHED_FIFO was asked for but not in effect on every thread (above): these numbers are not real-time ones");
    }
    for why in &faults {
        eprintln!("warning: teleoperation stopped during the daemon phase; statistics still cover the whole phase. {why}");
    }
    if let (Some(r), Some(d)) = (steal_reference, steal_daemons) {
        eprintln!("hypervisor steal (time the host ran something else on our CPUs): {r:.1} % during the reference, {d:.1} % during the daemons");
    }
    Ok(BenchReport {
        seconds: opts.seconds,
        realtime: if fifo { "fifo" } else { "other" },
        leader: timing(&l),
        follower: timing(&f),
        reference: r.timing,
        crypto,
        recorded,
        external,
    })
}

/// CPU time stolen by the hypervisor (`steal` in `/proc/stat`) over a phase:
/// a stall no guest priority can prevent.
struct Steal(Option<(u64, u64)>);

impl Steal {
    /// (steal, total) jiffies of all CPUs so far.
    fn read() -> Option<(u64, u64)> {
        let stat = std::fs::read_to_string("/proc/stat").ok()?;
        let cpu = stat.lines().next()?.strip_prefix("cpu ")?;
        let v: Vec<u64> = cpu
            .split_whitespace()
            .map(|x| x.parse().unwrap_or(0))
            .collect();
        Some((*v.get(7)?, v.iter().take(8).sum()))
    }

    fn start() -> Self {
        Self(Self::read())
    }

    /// Stolen share of CPU time since [`Steal::start`] (%).
    fn percent(&self) -> Option<f64> {
        let ((s0, t0), (s1, t1)) = (self.0?, Self::read()?);
        (t1 > t0).then(|| 100.0 * (s1 - s0) as f64 / (t1 - t0) as f64)
    }
}

fn cell(v: Option<f64>) -> String {
    v.map_or("—".into(), |v| format!("{v:.1}"))
}

fn ratio(d: Option<f64>, r: Option<f64>) -> String {
    match (d, r) {
        (Some(d), Some(r)) if r > 0.0 => format!("{:.2}×", d / r),
        _ => "—".into(),
    }
}

impl BenchReport {
    /// Side-by-side table: reference, leader and follower, with the ratio daemon/reference.
    pub fn table(&self) -> String {
        let mut out = format!(
            "teleop bench: {} s per phase, back to back (reference, then daemons); scheduling in effect: {}\n\
             {:<22}{:>11}{:>11}{:>8}{:>11}{:>8}\n",
            self.seconds, self.realtime, "(µs)", "reference", "leader", "ratio", "follower", "ratio"
        );
        let r = &self.reference;
        let rows: [(&str, Stat, Stat, Stat); 3] = [
            (
                "lateness",
                r.lateness_us,
                self.leader.lateness_us,
                self.follower.lateness_us,
            ),
            (
                "period",
                r.period_us,
                self.leader.period_us,
                self.follower.period_us,
            ),
            (
                "round trip",
                r.rtt_us,
                self.leader.rtt_us,
                self.follower.rtt_us,
            ),
        ];
        for (name, r, l, f) in rows {
            for (q, pick) in [
                ("p50", (|s: &Stat| s.p50) as fn(&Stat) -> Option<f64>),
                ("p99", |s| s.p99),
                ("p99.9", |s| s.p999),
                ("max", |s| s.max),
            ] {
                let (rv, lv, fv) = (pick(&r), pick(&l), pick(&f));
                out += &format!(
                    "{:<22}{:>11}{:>11}{:>8}{:>11}{:>8}\n",
                    format!("{name} {q}"),
                    cell(rv),
                    cell(lv),
                    ratio(lv, rv),
                    cell(fv),
                    ratio(fv, rv)
                );
            }
        }
        out += "reference round trip: 32-byte echo; daemons': state frame to the partner's echo of its timestamp\n";
        if let Some(rec) = &self.recorded {
            out += &rec.table();
        }
        if let Some(e) = &self.external {
            out += &e.table();
        }
        let c = &self.crypto;
        out += &format!(
            "link crypto per {}-byte LeaderState frame (Noise transport keys, ChaCha20-Poly1305; CPU time of one thread): seal {:.0} ns, open {:.0} ns, both {:.2} µs (wall clock {:.2} µs)\n",
            c.frame_bytes,
            c.seal_ns,
            c.open_ns,
            (c.seal_ns + c.open_ns) * 1e-3,
            c.wall_ns * 1e-3
        );
        out
    }
}
