//! `teleop demo --system crs-a465`: 001's 6-DOF system through the two
//! daemons on 127.0.0.1 with fresh throwaway keys, the same operator
//! procedure and safety machine as the 3-DOF demo ([`crate::demo`]), one
//! scenario of `teleop sim --list`'s crs-* in real time, a graceful stop,
//! and what the operator endpoints showed.
//!
//! What is measured: the clutch engaging at the operator's start-up
//! release, the largest force the leader received and reflected (the
//! sensorless estimate: no force sensor at the tool), the follower's
//! inverse-kinematics misses, the link's round trip and the loops' timing.
//! The simulator's true contact force is not reported here (the daemons
//! publish no ground truth for this system); `teleop sim --scenario
//! crs-writing` compares estimate and truth.

use crate::config::{SimConfig, System};
use crate::demo::{start_teleoperation, wait_for, Scratch};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use std::time::{Duration, Instant};
use teleop_runtime::bridge::Status;
use teleop_runtime::cartesian::scenario;
use teleop_runtime::daemon::{self, Hooks};

/// What the 6-DOF demo prints.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SixDemoReport {
    /// Scenario played.
    pub scenario: String,
    /// The scheme both daemons ran (`scheme`).
    pub scheme: String,
    /// Wall time teleoperating (s).
    pub teleoperated_s: f64,
    /// When the follower first reported the clutch engaged, after teleoperation started (s).
    pub engaged_after_s: Option<f64>,
    /// Largest force the leader received, ‖f‖ of the wrench (N).
    pub peak_force_n: f64,
    /// The follower's ticks with no feasible IK solution.
    pub no_solution_ticks: u64,
    /// The leader's link round trip, median (µs).
    pub rtt_p50_us: f64,
    /// Deadline misses of the two control loops.
    pub deadline_misses: (u64, u64),
    /// Faults seen while teleoperating (none in a good run).
    pub faults: Vec<String>,
    /// Whether Ctrl-C or SIGTERM ended the run early.
    pub interrupted: bool,
    /// The signal's number that ended it: the command exits with 128 + it.
    #[serde(skip)]
    pub signal: Option<i32>,
}

impl SixDemoReport {
    /// As text.
    pub fn table(&self) -> String {
        format!(
            "6-DOF demo ({}, scheme {}, CRS A465 + twin pantograph over loopback): teleoperated {:.1} s\n\
             clutch engaged {} after teleoperation started\n\
             peak force the leader received (the scheme's: estimate, sensor or -F_s) {:.1} N\n\
             IK without a feasible solution: {} ticks\n\
             link round trip p50 {:.0} µs; deadline misses leader {}, follower {}\n\
             faults: {}\n{}",
            self.scenario,
            self.scheme,
            self.teleoperated_s,
            self.engaged_after_s
                .map_or("never".to_string(), |t| format!("{t:.2} s")),
            self.peak_force_n,
            self.no_solution_ticks,
            self.rtt_p50_us,
            self.deadline_misses.0,
            self.deadline_misses.1,
            if self.faults.is_empty() {
                "none".to_string()
            } else {
                self.faults.join("; ")
            },
            if self.interrupted {
                "interrupted (Ctrl-C or SIGTERM): the figures above cover the run up to there\n"
            } else {
                ""
            }
        )
    }
}

fn cause(s: &Status) -> String {
    let fault = s.fault.map_or("none".to_string(), |(f, _)| f.to_string());
    match s.station_fault {
        Some(st) => format!("{fault} ({st})"),
        None => fault,
    }
}

/// Run the 6-DOF demo of `scenario` with `config` as the base.
///
/// # Errors
/// If a daemon fails to start, the procedure is refused, or a fault stops teleoperation.
pub async fn run(scenario_name: &str, config: SimConfig) -> Result<SixDemoReport> {
    let sc = scenario::find(scenario_name).with_context(|| {
        let names: Vec<_> = scenario::all().iter().map(|s| s.name).collect();
        format!(
            "unknown 6-DOF scenario {scenario_name:?}; choose one of {}",
            names.join(", ")
        )
    })?;
    let scratch = Scratch::new("teleop-demo6")?;
    run_in(&sc, config, &scratch).await
}

async fn run_in(
    sc: &scenario::CartesianScenario,
    mut cfg: SimConfig,
    scratch: &Scratch,
) -> Result<SixDemoReport> {
    let dir = scratch.dir.as_path();
    (cfg.robot, cfg.device) = System::CrsA465.keys();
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
    cfg.validate("<demo>")?;
    eprintln!(
        "starting leader (twin pantograph) and follower (CRS A465) on 127.0.0.1 with fresh key pairs (in {})",
        dir.display()
    );
    let leader = daemon::start_leader_with(&cfg, "<demo>", Hooks::default()).await?;
    cfg.follower_daemon.connect = leader.link_addr.context("leader address")?.to_string();
    let follower = daemon::start_follower_with(&cfg, "<demo>", Hooks::default()).await?;
    start_teleoperation(&leader, &follower).await?;
    eprintln!(
        "teleoperating: {} for {:.1} s (the operator presses and releases the clutch button at 0.1-0.2 s)",
        sc.name, sc.duration
    );
    let start = Instant::now();
    let (mut engaged_after, mut peak, mut faults) = (None, 0.0f64, Vec::new());
    while start.elapsed().as_secs_f64() < sc.duration && !scratch.interrupted() {
        tokio::time::sleep(Duration::from_millis(10)).await;
        let (l, f) = (leader.status(), follower.status());
        if !(l.teleoperating && f.teleoperating) {
            faults.push(format!("leader: {}; follower: {}", cause(&l), cause(&f)));
            break;
        }
        if let Some(c) = f.joints.cartesian {
            if c.engaged && engaged_after.is_none() {
                engaged_after = Some(start.elapsed().as_secs_f64());
            }
        }
        if let Some(c) = l.joints.cartesian {
            peak =
                peak.max((c.wrench[0].powi(2) + c.wrench[1].powi(2) + c.wrench[2].powi(2)).sqrt());
        }
    }
    let teleoperated = start.elapsed().as_secs_f64();
    let (l, f) = (leader.status(), follower.status());
    let report = SixDemoReport {
        scenario: sc.name.into(),
        scheme: cfg.cartesian_scheme("<demo>")?.name().into(),
        teleoperated_s: teleoperated,
        engaged_after_s: engaged_after,
        peak_force_n: peak,
        no_solution_ticks: f.joints.cartesian.map_or(0, |c| c.no_solution_ticks),
        rtt_p50_us: leader.operator.report().link_stats.rtt.p50_us,
        deadline_misses: (l.loop_stats.misses, f.loop_stats.misses),
        faults,
        interrupted: scratch.interrupted(),
        signal: scratch.signal(),
    };
    eprintln!("stopping gracefully");
    leader.stop();
    leader.wait().await;
    wait_for("the follower to power down", 5.0, || {
        !follower.status().amplifiers
    })
    .await?;
    follower.stop();
    follower.wait().await;
    if !report.faults.is_empty() {
        bail!(
            "teleoperation stopped after {:.1} s: {}",
            report.teleoperated_s,
            report.faults.join("; ")
        );
    }
    Ok(report)
}
