//! `teleop report`: the report of `teleop sim` (and the demo's loop and link
//! statistics) computed from a recording, through the same
//! [`Metrics::add`] as the lockstep simulator.
//!
//! The leader and the follower are aligned on the session clock (`log_time`,
//! Unix time on each daemon's host): every follower tick during which both
//! sides teleoperate is paired with the latest leader tick at or before it,
//! as the live demo did when it sampled both daemons at once. Script time is
//! the leader's (where its operator's script stood at that tick).

use crate::config::SimConfig;
use crate::recording::{Recording, Side};
use crate::report::{Metrics, Report};
use crate::scenario;
use crate::series::Series;
use anyhow::{bail, Context, Result};
use serde::Serialize;
use teleop_runtime::stats::{Histogram, LinkSummary, LoopSummary};

/// A side's loop and link statistics over the teleoperation window.
#[derive(Debug, Clone, Serialize)]
pub struct SideStats {
    /// `leader` or `follower`.
    pub side: String,
    /// Control-loop timing (µs).
    pub control_loop: LoopSummary,
    /// Link statistics: round trip from the recorded samples, frame counts at the end.
    pub link_stats: LinkSummary,
    /// Records the control thread dropped because the writer's ring was full.
    pub dropped_records: u64,
    /// Lateness that counts as a deadline miss (µs).
    pub miss_threshold_us: f64,
}

/// The report of a recording.
#[derive(Debug, Clone, Serialize)]
pub struct Replay {
    /// Tracking and force estimation, as `teleop sim` reports them.
    pub report: Report,
    /// The leader's loop and link statistics.
    pub leader: SideStats,
    /// The follower's.
    pub follower: SideStats,
    /// Where the data came from, and anything read short.
    pub sources: Vec<String>,
    /// Script time per second of run time (the 000 columns are for 1).
    pub script_rate: f64,
    /// The recording is of a lockstep simulation (`teleop sim --record`):
    /// no real-time loop or link to report.
    pub simulated: bool,
    /// The aligned ground truth, for `--plot`.
    #[serde(skip)]
    pub series: Series,
}

fn window_stats(s: &Side, from: u64, to: u64) -> SideStats {
    let mut period = Histogram::default();
    let mut lateness = Histogram::default();
    let inside: Vec<_> = s
        .timing
        .iter()
        .filter(|(at, _)| (from..=to).contains(at))
        .collect();
    for (_, t) in &inside {
        lateness.record(t.lateness_us.unwrap_or(f64::NAN));
        period.record(t.period_us.unwrap_or(f64::NAN));
    }
    let (first, last) = match (inside.first(), inside.last()) {
        (Some(f), Some(l)) => (f.1, l.1),
        _ => {
            let zero = crate::recording::Timing {
                lateness_us: None,
                period_us: None,
                misses: 0,
                skipped: 0,
                dropped_records: 0,
            };
            (zero, zero)
        }
    };
    let mut rtt = Histogram::default();
    for (_, r) in s.rtt.iter().filter(|(at, _)| (from..=to).contains(at)) {
        rtt.record(*r);
    }
    let link = s.link.map(|(_, l)| l).unwrap_or_default();
    SideStats {
        side: s.session.side.clone(),
        control_loop: LoopSummary {
            period: period.summary(),
            lateness: lateness.summary(),
            misses: last.misses - first.misses,
            skipped: last.skipped - first.skipped,
        },
        link_stats: LinkSummary {
            rtt: rtt.summary(),
            sent: link.sent,
            received: link.received,
            rejected: link.rejected,
            invalid: link.invalid,
            refused_connections: 0,
            sessions: link.sessions,
            ..LinkSummary::default()
        },
        dropped_records: s.timing.last().map_or(0, |t| t.1.dropped_records),
        miss_threshold_us: s.session.miss_threshold_us,
    }
}

/// The report of one session: `leader` and `follower` (from one recording or two).
///
/// # Errors
/// If the sides do not belong together, the configuration or scenario is
/// unknown, or the sides never teleoperated together.
pub fn replay(leader: &Side, follower: &Side, sources: Vec<String>) -> Result<Replay> {
    let ls = &leader.session;
    if ls.scenario != follower.session.scenario {
        bail!(
            "the leader plays {:?} and the follower {:?}: not one session",
            ls.scenario,
            follower.session.scenario
        );
    }
    let cfg = SimConfig::parse(&ls.config_toml, "<recorded configuration>")
        .context("the recording's configuration")?;
    let sc = scenario::find(&ls.scenario)
        .with_context(|| format!("the recording's scenario {:?} is unknown", ls.scenario))?;
    if leader.truth.is_empty() || follower.truth.is_empty() {
        bail!(
            "no ground truth in the recording (a hardware backend records none; one cut short early may hold none yet): the report needs the simulated truth"
        );
    }
    let mut metrics = Metrics::new(&cfg);
    let mut series = Series::with_capacity(follower.truth.len());
    let mut li = 0;
    let (mut from, mut to) = (None, 0);
    for (at, f) in &follower.truth {
        while li + 1 < leader.truth.len() && leader.truth[li + 1].0 <= *at {
            li += 1;
        }
        let (lat, l) = &leader.truth[li];
        if *lat > *at || !(l.teleoperating && f.teleoperating) {
            continue;
        }
        let t = l.script_time_s;
        metrics.add(t, l, f);
        series.push_truths(t, l, f);
        from.get_or_insert(*at);
        to = *at;
    }
    let Some(from) = from else {
        bail!("the leader and the follower never teleoperated together in this recording");
    };
    let wall = match ls.clock.as_str() {
        "simulated" => f64::NAN,
        _ => (to - from) as f64 * 1e-9,
    };
    let mismatch = crate::sim::mismatch_report(&cfg, sc.start);
    let report = metrics.report(sc.name, sc.contact, metrics.span(), wall, mismatch);
    Ok(Replay {
        report,
        leader: window_stats(leader, from, to),
        follower: window_stats(follower, from, to),
        sources,
        script_rate: ls.script_rate,
        simulated: ls.clock == "simulated",
        series,
    })
}

fn source(r: &Recording, side: &str) -> String {
    match &r.truncated {
        Some(why) => format!(
            "{side}: {} (read up to its last complete chunk: {why})",
            r.file
        ),
        None => format!("{side}: {}", r.file),
    }
}

/// What `teleop report` makes of one or two recordings.
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum Outcome {
    /// One session (one recording with both sides, or a leader's and a
    /// follower's recording aligned on the session clock).
    Session(Box<Replay>),
    /// Two runs side by side.
    Compare(Box<[Replay; 2]>),
}

/// Report on `recordings` (one or two).
///
/// # Errors
/// See [`replay`]; also two recordings that are neither one session's two
/// sides nor two whole runs.
pub fn report(recordings: &[Recording]) -> Result<Outcome> {
    let whole = |r: &Recording| -> Result<Option<Replay>> {
        match (r.side("leader"), r.side("follower")) {
            (Some(l), Some(f)) => Ok(Some(replay(
                l,
                f,
                vec![source(r, "leader"), source(r, "follower")],
            )?)),
            _ => Ok(None),
        }
    };
    match recordings {
        [r] => match whole(r)? {
            Some(x) => Ok(Outcome::Session(Box::new(x))),
            None => bail!(
                "{} holds only the {}; give the other side's recording too: teleop report {} OTHER.mcap",
                r.file,
                r.sides[0].session.side,
                r.file
            ),
        },
        [a, b] => {
            if let (Some(x), Some(y)) = (whole(a)?, whole(b)?) {
                return Ok(Outcome::Compare(Box::new([x, y])));
            }
            let find = |name: &str| {
                [a, b]
                    .into_iter()
                    .find_map(|r| r.side(name).map(|s| (s, source(r, name))))
            };
            match (find("leader"), find("follower")) {
                (Some((l, ls)), Some((f, fs))) => {
                    Ok(Outcome::Session(Box::new(replay(l, f, vec![ls, fs])?)))
                }
                _ => bail!(
                    "{} and {} hold no leader and follower between them",
                    a.file,
                    b.file
                ),
            }
        }
        _ => bail!("give one or two recordings"),
    }
}

fn line(s: &SideStats) -> String {
    let (l, k) = (&s.control_loop, &s.link_stats);
    format!(
        "{:<8} loop period p50 {:.0} / p99 {:.0} / max {:.0} µs, lateness p50 {:.0} / p99 {:.0} / max {:.0} µs, misses {}, skipped {} | frames sent {} received {} rejected {}{}{}",
        s.side,
        l.period.p50_us, l.period.p99_us, l.period.max_us,
        l.lateness.p50_us, l.lateness.p99_us, l.lateness.max_us,
        l.misses, l.skipped,
        k.sent, k.received, k.rejected,
        if k.rtt.count > 0 { format!(" | RTT at the control loop p50 {:.0} / p99 {:.0} / max {:.0} µs", k.rtt.p50_us, k.rtt.p99_us, k.rtt.max_us) } else { String::new() },
        if s.dropped_records > 0 { format!(" | recording dropped {} records", s.dropped_records) } else { String::new() },
    )
}

/// Ticks per deadline miss above which the run's timing is not trusted.
const MISS_WARNING_FRACTION: f64 = 1e-3;

impl Replay {
    /// The table of `teleop sim` plus loop and link statistics, their
    /// definitions, and warnings.
    pub fn table(&self) -> String {
        use std::fmt::Write;
        let mut s = self.report.table();
        let rate = self.script_rate;
        if (rate - 1.0).abs() > 1e-9 {
            let _ = writeln!(
                s,
                "the script ran at {rate}x: the operator's hand moved {rate}x faster than in 000's experiments, so the 000 columns are no verdict for this run (errors grow with speed); `teleop demo --script-rate 1`, or the lockstep `teleop sim --scenario {}`, is the run to hold against them",
                self.report.scenario
            );
        } else {
            let _ = writeln!(
                s,
                "against 000 at the same speed: better on every joint (max and mean): {}",
                if self.report.beats_paper() {
                    "yes"
                } else {
                    "NO"
                }
            );
        }
        if self.simulated {
            let _ = writeln!(
                s,
                "\n(a lockstep simulation's recording: no real-time loop or link statistics)"
            );
            for src in &self.sources {
                let _ = writeln!(s, "from {src}");
            }
            return s;
        }
        let _ = writeln!(
            s,
            "\nloop and link statistics (real time, during teleoperation):"
        );
        for side in [&self.leader, &self.follower] {
            let _ = writeln!(s, "  {}", line(side));
        }
        let threshold = self.leader.miss_threshold_us;
        let _ = writeln!(
            s,
            "  (lateness: how late a tick started after its deadline; a miss is a tick more than {threshold:.0} µs late; skipped: ticks left out to resynchronise after a tick more than a period late; RTT at the control loop: taken when the control thread reads the partner's echo, so it holds the state's wait for that side's next tick, up to a period, which the link's own figure (the live line, /status, teleop bench) leaves out)"
        );
        for side in [&self.leader, &self.follower] {
            let l = &side.control_loop;
            let ticks = l.period.count.max(1) as f64;
            if (l.misses + l.skipped) as f64 > MISS_WARNING_FRACTION * ticks {
                let _ = writeln!(
                    s,
                    "warning: the {} missed {} deadlines and skipped {} ticks in {} ticks: the host was loaded, and the figures above include its effect (see README, real-time set-up)",
                    side.side, l.misses, l.skipped, l.period.count
                );
            }
            if side.dropped_records > 0 {
                let _ = writeln!(
                    s,
                    "warning: the {}'s recording dropped {} records (writer ring full): the figures above miss those ticks",
                    side.side, side.dropped_records
                );
            }
        }
        for src in &self.sources {
            let _ = writeln!(s, "from {src}");
        }
        s
    }
}

impl Outcome {
    /// Human-readable text.
    pub fn table(&self) -> String {
        match self {
            Self::Session(r) => r.table(),
            Self::Compare(pair) => {
                use std::fmt::Write;
                let [a, b] = &**pair;
                let mut s = format!("A:\n{}\nB:\n{}\n", a.table(), b.table());
                let _ = writeln!(s, "{:<34} {:>12} {:>12}", "A vs B", "A", "B");
                for (ja, jb) in a.report.joints.iter().zip(&b.report.joints) {
                    let _ = writeln!(
                        s,
                        "{:<34} {:>12.4} {:>12.4}",
                        format!("{} max|e| deg", ja.name),
                        ja.max_abs_error_deg,
                        jb.max_abs_error_deg
                    );
                    let _ = writeln!(
                        s,
                        "{:<34} {:>12.4} {:>12.4}",
                        format!("{} mean|e| deg", ja.name),
                        ja.mean_abs_error_deg,
                        jb.mean_abs_error_deg
                    );
                }
                let (pa, pb) = (
                    &a.report.reaction_torque_per_joint,
                    &b.report.reaction_torque_per_joint,
                );
                for (ra, rb) in pa.iter().zip(pb).filter(|(ra, rb)| ra.joint == rb.joint) {
                    let _ = writeln!(
                        s,
                        "{:<34} {:>12.2} {:>12.2}",
                        format!("{} τ̂_e RMSE N·m", ra.joint),
                        ra.rmse_nm,
                        rb.rmse_nm
                    );
                }
                if let (Some(ra), Some(rb)) = (&a.report.reaction_torque, &b.report.reaction_torque)
                {
                    let _ = writeln!(
                        s,
                        "{:<34} {:>12.3} {:>12.3}",
                        "felt RMSE N·m", ra.felt.rmse_nm, rb.felt.rmse_nm
                    );
                }
                for (name, x, y) in [
                    ("leader lateness p99 µs", &a.leader, &b.leader),
                    ("follower lateness p99 µs", &a.follower, &b.follower),
                ] {
                    let _ = writeln!(
                        s,
                        "{:<34} {:>12.0} {:>12.0}",
                        name, x.control_loop.lateness.p99_us, y.control_loop.lateness.p99_us
                    );
                }
                s
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(side: &str, misses: u64, ticks: u64) -> SideStats {
        let mut control_loop = LoopSummary::default();
        control_loop.period.count = ticks;
        control_loop.misses = misses;
        SideStats {
            side: side.into(),
            control_loop,
            link_stats: LinkSummary::default(),
            dropped_records: 0,
            miss_threshold_us: 5000.0,
        }
    }

    fn replay(leader_misses: u64, rate: f64) -> Replay {
        let cfg = SimConfig::default();
        let mismatch = crate::sim::mismatch_report(&cfg, nalgebra::Vector3::zeros());
        Replay {
            report: Metrics::new(&cfg).report("ee-contact", true, 1.0, 1.0, mismatch),
            leader: stats("leader", leader_misses, 29_000),
            follower: stats("follower", 0, 29_000),
            sources: vec![],
            script_rate: rate,
            simulated: false,
            series: Series::default(),
        }
    }

    #[test]
    fn many_deadline_misses_warn_and_the_terms_are_defined() {
        let quiet = replay(0, 1.0).table();
        assert!(!quiet.contains("warning"), "{quiet}");
        assert!(quiet.contains("skipped: ticks left out"), "{quiet}");
        assert!(quiet.contains("pert.: peak |J ψ̂|"), "{quiet}");
        let loaded = replay(83, 1.0).table();
        assert!(
            loaded.contains("warning: the leader missed 83 deadlines"),
            "{loaded}"
        );
    }

    #[test]
    fn a_fast_script_says_the_paper_columns_are_no_verdict() {
        let t = replay(0, 2.0).table();
        assert!(t.contains("the script ran at 2x"), "{t}");
        assert!(replay(0, 1.0)
            .table()
            .contains("against 000 at the same speed"));
    }
}
