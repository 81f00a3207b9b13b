//! `teleop demo`: a leader and a follower daemon on 127.0.0.1, with simulated
//! hardware and fresh throwaway key pairs, talking over real loopback sockets; the operator
//! procedure of 000 §4.1; the `ee-contact` scenario in real time; a graceful
//! stop; and the report of `teleop sim` plus loop and link statistics, made
//! from the demo's own MCAP recording (`teleop report` on it prints the same,
//! less the passivity observers and the netem's counts, which are read from
//! the daemons). Ctrl-C or SIGTERM ends the run early the same way
//! ([`Scratch`]).

use crate::config::SimConfig;
use crate::netem::{NetemArgs, NetemStats};
use crate::replay::Replay;
use crate::scenario;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use teleop_protocol::safety::{Refused, Side};
use teleop_runtime::bridge::{OperatorCommand, Passivity};
use teleop_runtime::daemon::{self, Hooks, Running};
use teleop_runtime::record::{self, Recorder, SessionInfo, Source};

mod scratch;
pub(crate) use scratch::Scratch;

/// Demo settings.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Scenario to play.
    pub scenario: String,
    /// Play the operator's script this many times faster than real time.
    pub script_rate: f64,
    /// Script time to start from (s).
    pub script_start: f64,
    /// Base configuration (network addresses are replaced by ephemeral loopback ones).
    pub config: SimConfig,
    /// Keep the recording here (else it goes to a temporary file, removed after the report).
    pub record: Option<PathBuf>,
    /// Hardware of both daemons.
    pub backend: Backend,
    /// A `teleop netem` between the follower and the leader with these
    /// impairments (its `listen`, `forward` and `udp` are set here: the
    /// leader's link address, and datagrams too under `link.transport =
    /// "udp"`); `None`: the follower connects straight.
    pub netem: Option<NetemArgs>,
}

/// Hardware of both daemons (`HARDWARE.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Backend {
    /// Simulated plants in the daemons' processes.
    #[default]
    Sim,
    /// Each daemon drives a `teleop mock-driver` process over its socket.
    External,
}

/// What the demo prints (the report of its own recording).
#[derive(Debug, Serialize)]
pub struct DemoReport {
    /// The report, loop and link statistics, from the recording.
    #[serde(flatten)]
    pub replay: Replay,
    /// The recording, if kept (`--record`).
    pub recording: Option<String>,
    /// Each side's passivity observer as the session ended (J): leader,
    /// follower; `None` for a side whose scheme has none.
    pub passivity: [Option<Passivity>; 2],
    /// What the `teleop netem` between the daemons did, if there was one.
    pub netem: Option<NetemReport>,
    /// The script time (s) at which Ctrl-C or SIGTERM ended the run early.
    pub interrupted_at_s: Option<f64>,
    /// The signal's number that ended it: the command exits with 128 + it.
    #[serde(skip)]
    pub signal: Option<i32>,
}

/// The impairments of the demo's `teleop netem` and what it did.
#[derive(Debug, Serialize)]
pub struct NetemReport {
    /// One-way delay (ms), jitter (ms), mean loss (%) and mean burst
    /// length (packets), each way.
    pub delay_ms: f64,
    /// Jitter (ms).
    pub jitter_ms: f64,
    /// Mean loss (%).
    pub loss_pct: f64,
    /// Mean loss burst (packets).
    pub burst: f64,
    /// Whether the state datagrams went through it (`link.transport = "udp"`).
    pub udp: bool,
    /// Its counts per direction.
    pub stats: NetemStats,
}

/// Wait up to `secs` for `cond`, polling every 5 ms.
///
/// # Errors
/// "timed out waiting for `what`".
pub(crate) async fn wait_for(what: &str, secs: f64, mut cond: impl FnMut() -> bool) -> Result<()> {
    let until = Instant::now() + Duration::from_secs_f64(secs);
    while !cond() {
        if Instant::now() > until {
            bail!("timed out waiting for {what}");
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    Ok(())
}

/// Give `side`'s daemon the operator command `c` and print its answer.
///
/// # Errors
/// If it is refused, with the reason.
pub(crate) async fn command(d: &Running, side: &str, c: OperatorCommand) -> Result<()> {
    let mut r = d.operator.command(c).await;
    // One that waited too long for a stalled loop is given again, as an
    // operator would.
    for _ in 0..3 {
        if r.error.as_deref() != Some(&Refused::Expired.to_string()) {
            break;
        }
        r = d.operator.command(c).await;
    }
    eprintln!(
        "  {side:<8} {:<10} -> {}",
        format!("{c:?}"),
        r.error.as_deref().unwrap_or("ok")
    );
    if r.ok {
        Ok(())
    } else {
        bail!("{side}: {c:?} refused: {}", r.error.unwrap_or_default())
    }
}

/// The operator procedure of 000 §4.1 on both daemons once the link is up:
/// switch on both, Read on the leader, then on the follower (retried while
/// the follower has not yet seen the leader's Read), and wait for
/// teleoperation (after the ramped alignment, which takes as long as its
/// path needs: up to 20 s).
///
/// # Errors
/// A refused command, or a link or teleoperation that does not come.
pub(crate) async fn start_teleoperation(leader: &Running, follower: &Running) -> Result<()> {
    wait_for("the link", 10.0, || {
        leader.status().link && follower.status().link
    })
    .await?;
    eprintln!("link green; operator procedure (000 §4.1):");
    command(leader, "leader", OperatorCommand::SwitchOn).await?;
    command(follower, "follower", OperatorCommand::SwitchOn).await?;
    command(leader, "leader", OperatorCommand::Read).await?;
    // The follower learns of the leader's Read from the leader's next state
    // frame; on a loaded host that can take a while, so retry as an operator would.
    let until = Instant::now() + Duration::from_secs(5);
    loop {
        let r = follower.operator.command(OperatorCommand::Read).await;
        let waiting = [Refused::LeaderNotReading, Refused::Expired]
            .iter()
            .any(|w| r.error.as_deref() == Some(&w.to_string()));
        if r.ok || !waiting || Instant::now() > until {
            eprintln!(
                "  {:<8} {:<10} -> {}",
                "follower",
                "Read",
                r.error.as_deref().unwrap_or("ok")
            );
            if !r.ok {
                bail!("follower: Read refused: {}", r.error.unwrap_or_default());
            }
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    wait_for("teleoperation", 20.0, || {
        leader.status().teleoperating && follower.status().teleoperating
    })
    .await?;
    Ok(())
}

/// The scenario called `name`, or an error that lists them.
///
/// # Errors
/// If there is none of that name.
pub fn find_scenario(name: &str) -> Result<scenario::Scenario> {
    scenario::find(name).ok_or_else(|| {
        let names: Vec<_> = scenario::all()
            .into_iter()
            .chain(scenario::comparison())
            .map(|s| s.name)
            .collect();
        let six: Vec<_> = teleop_runtime::cartesian::scenario::all()
            .iter()
            .map(|s| s.name)
            .collect();
        anyhow::anyhow!(
            "unknown scenario {name:?}; choose one of {} (the 6-DOF system's, with --system crs-a465 or robot = \"crs-a465\": {}; teleop sim --list describes them)",
            names.join(", "),
            six.join(", ")
        )
    })
}

/// The live line: script time, link round trip, the follower's largest
/// following error and its τ̂_e on the contact joint.
fn live(script_time: f64, leader: &Running, follower: &Running) -> String {
    let (l, f) = (leader.operator.report(), follower.operator.report());
    let err = f
        .joints
        .following_error_deg
        .iter()
        .fold(0.0_f64, |m, e| m.max(e.abs()));
    format!(
        "script {:6.1} s | link RTT p50 {:5.0} µs | follower error {:6.3} deg | τ̂_e {:7.1} N·m",
        script_time,
        l.link_stats.rtt.p50_us,
        err,
        f.joints.estimated_torque_nm[crate::report::WALL_JOINT],
    )
}

/// Run the demo.
///
/// # Errors
/// If a daemon fails to start, the procedure is refused, or a fault stops teleoperation.
pub async fn run(opts: DemoOptions) -> Result<DemoReport> {
    let sc = find_scenario(&opts.scenario)?;
    let scratch = Scratch::new("teleop-demo")?;
    run_in(&opts, &sc, &scratch).await
}

async fn run_in(
    opts: &DemoOptions,
    sc: &scenario::Scenario,
    scratch: &Scratch,
) -> Result<DemoReport> {
    let dir = scratch.dir.as_path();
    let mut cfg = opts.config.clone();
    // Throwaway key pairs, made afresh for every run: the repository ships no
    // private key anyone could copy into a real installation.
    teleop_runtime::keyfile::throwaway_pair(&mut cfg, dir)?;
    let token = dir.join("operator.token");
    let _ = std::fs::remove_file(&token);
    teleop_runtime::token::generate(&token)?;
    cfg.leader_daemon.listen = "127.0.0.1:0".into();
    cfg.leader_daemon.operator = "127.0.0.1:0".into();
    cfg.follower_daemon.operator = "127.0.0.1:0".into();
    cfg.leader_daemon.operator_token_file = Some(token.clone());
    cfg.follower_daemon.operator_token_file = Some(token.clone());
    cfg.leader_daemon.scenario = sc.name.into();
    cfg.follower_daemon.scenario = sc.name.into();
    cfg.leader_daemon.script_rate = opts.script_rate;
    cfg.leader_daemon.script_start_s = opts.script_start;
    cfg.validate("<demo>")?;
    let _drivers = match opts.backend {
        Backend::Sim => None,
        Backend::External => {
            eprintln!(
                "starting two mock drivers (teleop mock-driver) in {}",
                dir.display()
            );
            Some(crate::mock_driver::Drivers::start(&mut cfg, dir)?)
        }
    };

    // The demo's report is the report of its own recording.
    let path = opts.record.clone().unwrap_or_else(|| dir.join("demo.mcap"));
    let file = Recorder::create(&path)?;
    let (ltx, lrx) = record::ring();
    let (ftx, frx) = record::ring();
    eprintln!(
        "starting leader and follower on 127.0.0.1 with fresh key pairs (in {}) and operator token ({})",
        dir.display(),
        token.display()
    );
    let mut leader = daemon::start_leader_with(&cfg, "<demo>", Hooks { record: Some(ltx) }).await?;
    let leader_link = leader.link_addr.context("leader address")?;
    cfg.follower_daemon.connect = leader_link.to_string();
    let netem = match &opts.netem {
        Some(args) => {
            let args = NetemArgs {
                listen: "127.0.0.1:0".into(),
                forward: leader_link.to_string(),
                udp: cfg.link.transport == teleop_runtime::config::TransportConfig::Udp,
                ..args.clone()
            };
            let n = crate::netem::start(&args).await?;
            eprintln!(
                "the follower connects through teleop netem at {} ({} ms ± {} ms each way, {} % loss{})",
                n.local_addr,
                args.delay_ms,
                args.jitter_ms,
                args.loss_pct,
                if args.udp { ", datagrams too" } else { "" }
            );
            cfg.follower_daemon.connect = n.local_addr.to_string();
            Some((args, n))
        }
        None => None,
    };
    let follower = daemon::start_follower_with(&cfg, "<demo>", Hooks { record: Some(ftx) }).await?;
    let source = |side, records, d: &Running| Source {
        side,
        records,
        link: Some(d.link_stats.clone()),
        session: SessionInfo::new(&cfg, side, "real", d.epoch_unix_ns),
    };
    let recorder = Recorder::start(
        file,
        &path,
        vec![
            source(Side::Leader, lrx, &leader),
            source(Side::Follower, frx, &follower),
        ],
    )?;
    for d in [&leader, &follower] {
        d.operator.set_recording(path.display().to_string());
    }
    eprintln!(
        "  leader   operator console http://{}/ (JSON: /status)",
        leader.operator_addr
    );
    eprintln!(
        "  follower operator console http://{}/ (JSON: /status)",
        follower.operator_addr
    );
    eprintln!("  recording both to {}", path.display());
    start_teleoperation(&leader, &follower).await?;

    let real = (sc.duration - opts.script_start) / opts.script_rate;
    eprintln!(
        "teleoperating: {} from script time {:.0} s at {}x for {:.0} s of wall time",
        sc.name, opts.script_start, opts.script_rate, real
    );
    let tty = std::io::stderr().is_terminal();
    let every = if tty { 0.2 } else { 5.0 };
    let start = Instant::now();
    let mut shown = 0.0;
    let mut interrupted_at_s = None;
    while start.elapsed().as_secs_f64() < real {
        tokio::time::sleep(Duration::from_millis(10)).await;
        if scratch.interrupted() {
            if tty {
                eprintln!();
            }
            interrupted_at_s = Some(leader.truth.read().script_time_s);
            break;
        }
        if !(leader.status().teleoperating && follower.status().teleoperating) {
            if tty {
                eprintln!();
            }
            let cause = |s: teleop_runtime::bridge::Status| {
                let fault = s.fault.map_or("none".to_string(), |(f, _)| f.to_string());
                match s.station_fault {
                    Some(st) => format!("{fault} ({st})"),
                    None => fault,
                }
            };
            let at = leader.truth.read().script_time_s;
            // The side that did not stop first learns of it a moment later
            // (the close crosses the link): give it that moment, so that
            // both causes are shown, not "none" for one of them.
            let settled = wait_for("both sides' causes", 0.5, || {
                leader.status().fault.is_some() && follower.status().fault.is_some()
            })
            .await
            .is_ok();
            bail!(
                "teleoperation stopped at script time {:.1} s: leader: {}; follower: {}{}",
                at,
                cause(leader.status()),
                cause(follower.status()),
                if settled {
                    ""
                } else {
                    " (a side with none had not latched a cause within 0.5 s)"
                }
            );
        }
        if start.elapsed().as_secs_f64() >= shown + every {
            shown = start.elapsed().as_secs_f64();
            let line = live(leader.truth.read().script_time_s, &leader, &follower);
            if tty {
                eprint!("\r  {line}");
            } else {
                eprintln!("  {line}");
            }
        }
    }
    if tty {
        eprintln!();
    }
    let passivity = [
        leader.status().joints.passivity,
        follower.status().joints.passivity,
    ];
    eprintln!("stopping gracefully");
    leader.stop();
    leader.wait().await;
    wait_for("the follower to power down", 5.0, || {
        !follower.status().amplifiers
    })
    .await?;
    follower.stop();
    follower.wait().await;
    let written = tokio::task::spawn_blocking(move || recorder.finish()).await??;
    let rec = crate::recording::read(&path)?;
    eprintln!("recorded {written} records; report from {}", path.display());
    let replay = crate::replay::report(std::slice::from_ref(&rec))?;
    let crate::replay::Outcome::Session(replay) = replay else {
        bail!("the demo's recording holds two runs");
    };
    Ok(DemoReport {
        replay: *replay,
        recording: opts.record.as_ref().map(|p| p.display().to_string()),
        passivity,
        netem: netem.map(|(a, n)| NetemReport {
            delay_ms: a.delay_ms,
            jitter_ms: a.jitter_ms,
            loss_pct: a.loss_pct,
            burst: a.burst,
            udp: a.udp,
            stats: n.stop(),
        }),
        interrupted_at_s,
        signal: scratch.signal(),
    })
}

impl DemoReport {
    /// The report of the recording, each side's passivity observer and the
    /// netem's counts.
    pub fn table(&self) -> String {
        use std::fmt::Write;
        let mut s = self.replay.table();
        if self.recording.is_none() {
            let _ = writeln!(
                s,
                "(that recording was the run's temporary file and is removed with it; --record FILE keeps one)"
            );
        }
        if let Some(t) = self.interrupted_at_s {
            let _ = writeln!(
                s,
                "interrupted (Ctrl-C or SIGTERM) at script time {t:.1} s: the figures above cover the run up to there"
            );
        }
        for (side, p) in ["leader", "follower"].iter().zip(&self.passivity) {
            if let Some(p) = p {
                let _ = writeln!(
                    s,
                    "passivity observer, {side}: lowest {:.3} J, at the end {:.3} J (its device put in {:.3} J, took out {:.3} J)",
                    p.lowest_j, p.observed_j, p.input_j, p.output_j
                );
            }
        }
        if let Some(n) = &self.netem {
            let pct = |x: &teleop_sim::impairment::ImpairmentStats| {
                100.0 * x.lost as f64 / (x.sent.max(1)) as f64
            };
            let _ = writeln!(
                s,
                "teleop netem between the daemons ({} ms ± {} ms, {} % loss, bursts of {} each way; {}): follower → leader {} sent, {} lost ({:.1} %); leader → follower {} sent, {} lost ({:.1} %)",
                n.delay_ms,
                n.jitter_ms,
                n.loss_pct,
                n.burst,
                if n.udp { "the state datagrams" } else { "the TCP stream" },
                n.stats.forward.sent,
                n.stats.forward.lost,
                pct(&n.stats.forward),
                n.stats.backward.sent,
                n.stats.backward.lost,
                pct(&n.stats.backward),
            );
        }
        s
    }
}
