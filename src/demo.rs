//! `teleop demo`: a leader and a follower daemon on 127.0.0.1, with simulated
//! hardware and fresh throwaway key pairs, talking over real loopback sockets; the operator
//! procedure of 000 §4.1; the `ee-contact` scenario in real time; a graceful
//! stop; and the report of `teleop sim` plus loop and link statistics.

use crate::config::SimConfig;
use crate::report::{ContactMetrics, JointMetrics, Report};
use crate::scenario;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::time::{Duration, Instant};
use teleop_protocol::safety::Refused;
use teleop_runtime::bridge::{OperatorCommand, StatusReport};
use teleop_runtime::daemon::{self, Running};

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
}

/// What the demo prints with `--json`.
#[derive(Debug, Serialize)]
pub struct DemoReport {
    /// Tracking and force estimation, as `teleop sim` reports them.
    pub report: Report,
    /// Leader status at the end of teleoperation (loop and link statistics).
    pub leader: StatusReport,
    /// Follower status at the end of teleoperation.
    pub follower: StatusReport,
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
    let r = d.operator.command(c).await;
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

/// Run the demo.
///
/// # Errors
/// If a daemon fails to start, the procedure is refused, or a fault stops teleoperation.
pub async fn run(opts: DemoOptions) -> Result<DemoReport> {
    let sc = scenario::find(&opts.scenario)
        .with_context(|| format!("unknown scenario {:?}", opts.scenario))?;
    let dir = std::env::temp_dir().join(format!("teleop-demo-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let mut cfg = opts.config;
    // Throwaway key pairs, made afresh for every run: the repository ships no
    // private key anyone could copy into a real installation.
    teleop_runtime::keyfile::throwaway_pair(&mut cfg, &dir)?;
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

    eprintln!(
        "starting leader and follower on 127.0.0.1 with fresh key pairs (in {}) and operator token ({})",
        dir.display(),
        token.display()
    );
    let mut leader = daemon::start_leader(&cfg, "<demo>").await?;
    cfg.follower_daemon.connect = leader.link_addr.context("leader address")?.to_string();
    let mut follower = daemon::start_follower(&cfg, "<demo>").await?;
    eprintln!(
        "  leader   operator console http://{}/ (JSON: /status)",
        leader.operator_addr
    );
    eprintln!(
        "  follower operator console http://{}/ (JSON: /status)",
        follower.operator_addr
    );
    wait_for("the link", 10.0, || {
        leader.status().link && follower.status().link
    })
    .await?;
    eprintln!("link green; operator procedure (000 §4.1):");
    command(&leader, "leader", OperatorCommand::SwitchOn).await?;
    command(&follower, "follower", OperatorCommand::SwitchOn).await?;
    command(&leader, "leader", OperatorCommand::Read).await?;
    // The follower learns of the leader's Read from the leader's next state
    // frame; on a loaded host that can take a while, so retry as an operator would.
    let until = Instant::now() + Duration::from_secs(5);
    loop {
        let r = follower.operator.command(OperatorCommand::Read).await;
        let waiting = r.error.as_deref() == Some(&Refused::LeaderNotReading.to_string());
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
    wait_for("teleoperation", 5.0, || {
        leader.status().teleoperating && follower.status().teleoperating
    })
    .await?;

    let real = (sc.duration - opts.script_start) / opts.script_rate;
    eprintln!(
        "teleoperating: {} from script time {:.0} s at {}x for {:.0} s of wall time",
        sc.name, opts.script_start, opts.script_rate, real
    );
    let mut joints = [JointMetrics::default(); 3];
    let mut contact = ContactMetrics::default();
    let w = 2;
    let stiffness = cfg.leader.target_stiffness[w];
    let kf = cfg.leader.force_gain[w];
    let start = Instant::now();
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    let mut last_us = 0;
    while start.elapsed().as_secs_f64() < real {
        tick.tick().await;
        let (l, f) = (*leader.truth.read(), *follower.truth.read());
        if !(leader.status().teleoperating && follower.status().teleoperating) {
            let cause = |s: teleop_runtime::bridge::Status| {
                let fault = s.fault.map_or("none".to_string(), |(f, _)| f.to_string());
                match s.station_fault {
                    Some(st) => format!("{fault} ({st})"),
                    None => fault,
                }
            };
            bail!(
                "teleoperation stopped at script time {:.1} s: leader: {}; follower: {}",
                opts.script_start + start.elapsed().as_secs_f64() * opts.script_rate,
                cause(leader.status()),
                cause(follower.status())
            );
        }
        if f.time_us == last_us {
            continue;
        }
        last_us = f.time_us;
        let t = opts.script_start + start.elapsed().as_secs_f64() * opts.script_rate;
        for (j, m) in joints.iter_mut().enumerate() {
            m.add(
                t,
                l.positions[j] - f.positions[j],
                l.perturbation_torque[j],
                f.perturbation_torque[j],
            );
        }
        let felt = l.tau_h[w] - stiffness * l.positions[w];
        contact.add(
            t,
            f.tau_e[w],
            f.tau_e_hat[w],
            kf * f.tau_e[w],
            felt,
            l.positions[w] - f.positions[w],
        );
    }
    let wall = start.elapsed().as_secs_f64();
    let (lr, fr) = (leader.operator.report(), follower.operator.report());
    eprintln!("stopping gracefully");
    leader.stop();
    leader.wait().await;
    wait_for("the follower to power down", 5.0, || {
        !follower.status().amplifiers
    })
    .await?;
    follower.stop();
    follower.wait().await;
    let _ = std::fs::remove_dir_all(&dir);
    let mismatch = crate::sim::mismatch_report(&cfg, sc.start);
    let report = Report::new(
        sc.name,
        sc.duration - opts.script_start,
        wall,
        &joints,
        sc.contact.then_some((w, &contact)),
        mismatch,
    );
    Ok(DemoReport {
        report,
        leader: lr,
        follower: fr,
    })
}

fn line(s: &StatusReport) -> String {
    let (l, k) = (&s.control_loop, &s.link_stats);
    format!(
        "{:<8} loop period p50 {:.0} / p99 {:.0} / max {:.0} µs, lateness p50 {:.0} / p99 {:.0} / max {:.0} µs, misses {}, skipped {} | frames sent {} received {} rejected {}{}",
        s.side,
        l.period.p50_us, l.period.p99_us, l.period.max_us,
        l.lateness.p50_us, l.lateness.p99_us, l.lateness.max_us,
        l.misses, l.skipped,
        k.sent, k.received, k.rejected,
        if k.rtt.count > 0 { format!(" | RTT p50 {:.0} / p99 {:.0} / max {:.0} µs", k.rtt.p50_us, k.rtt.p99_us, k.rtt.max_us) } else { String::new() },
    )
}

impl DemoReport {
    /// The table of `teleop sim` plus loop and link statistics.
    pub fn table(&self) -> String {
        format!(
            "{}\nloop and link statistics (real time, loopback):\n  {}\n  {}\n",
            self.report.table(),
            line(&self.leader),
            line(&self.follower)
        )
    }
}
