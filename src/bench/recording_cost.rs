//! `teleop bench --record`: what recording costs the control loops, measured
//! in interleaved pairs of daemon phases, one without recording and one with
//! both daemons recording into a temporary MCAP file.
//!
//! One pair of phases is not enough on a shared VM: the host's own stalls
//! (a bare reference loop sees 20 ms freezes at times) drift over tens of
//! seconds and were larger than the recording's effect in back-to-back runs.
//! So the pairs alternate their order (off, on; then on, off; …) to cancel a
//! drift, and the verdict compares the **median over the rounds** of each
//! phase's lateness p99, with every round printed beside it.

use super::{cell, ratio, DaemonPhase, Stat};
use anyhow::Result;
use serde::Serialize;
use std::path::Path;
use teleop_runtime::bridge::StatusReport;

/// The recording's cost may be at most this share of the lateness p99
/// without it (issue: "within 10 %").
pub const ALLOWED_INCREASE: f64 = 0.10;

/// Lateness of both daemons in one phase (µs).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Lateness {
    /// The leader's control loop.
    pub leader: Stat,
    /// The follower's control loop.
    pub follower: Stat,
}

/// One round: the same phase with and without recording, back to back.
#[derive(Debug, Clone, Serialize)]
pub struct Round {
    /// The recording phase ran first in this round.
    pub recording_first: bool,
    /// Without recording.
    pub off: Lateness,
    /// Both daemons recording.
    pub on: Lateness,
}

/// `--record`: every round, the medians and their ratio.
#[derive(Debug, Clone, Serialize)]
pub struct Recorded {
    /// The rounds, in the order run.
    pub rounds: Vec<Round>,
    /// Median over the rounds of the leader's lateness p99, recording on ÷ off.
    pub leader_p99_ratio: Option<f64>,
    /// The same for the follower.
    pub follower_p99_ratio: Option<f64>,
    /// Records the control threads dropped (writer ring full), all rounds.
    pub dropped_records: u64,
    /// Size of the largest recording (bytes).
    pub bytes: u64,
}

fn lateness(l: &StatusReport, f: &StatusReport) -> Lateness {
    Lateness {
        leader: l.control_loop.lateness.into(),
        follower: f.control_loop.lateness.into(),
    }
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => None,
        _ if n % 2 == 1 => Some(v[n / 2]),
        _ => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}

/// Median over the rounds of `pick`'s p99, on ÷ off.
fn p99_ratio(rounds: &[Round], pick: fn(&Lateness) -> Stat) -> Option<f64> {
    let of = |on: bool| {
        median(
            rounds
                .iter()
                .filter_map(|r| pick(if on { &r.on } else { &r.off }).p99)
                .collect(),
        )
    };
    match (of(true), of(false)) {
        (Some(on), Some(off)) if off > 0.0 => Some(on / off),
        _ => None,
    }
}

/// Run `rounds` pairs; `phase(path)` runs one daemon phase, recording into
/// `path` if given.
///
/// # Errors
/// A phase that fails to run.
pub fn measure(
    rounds: usize,
    seconds: f64,
    path: &Path,
    mut phase: impl FnMut(Option<&Path>) -> Result<DaemonPhase>,
) -> Result<Recorded> {
    let mut out = Vec::with_capacity(rounds);
    let (mut dropped, mut bytes) = (0, 0);
    for i in 0..rounds {
        let recording_first = i % 2 == 1;
        let (mut off, mut on) = (None, None);
        for record in [recording_first, !recording_first] {
            eprintln!(
                "round {}/{rounds}: daemons {}, {seconds} s",
                i + 1,
                if record { "recording" } else { "not recording" }
            );
            let (l, f, faults) = phase(record.then_some(path))?;
            for why in &faults {
                eprintln!("warning: teleoperation stopped during this phase; statistics still cover it. {why}");
            }
            if record {
                bytes = bytes.max(std::fs::metadata(path).map_or(0, |m| m.len()));
                std::fs::remove_file(path).ok();
                let d = |s: &StatusReport| s.recording.as_ref().map_or(0, |r| r.dropped_records);
                dropped += d(&l) + d(&f);
                on = Some(lateness(&l, &f));
            } else {
                off = Some(lateness(&l, &f));
            }
        }
        if let (Some(off), Some(on)) = (off, on) {
            out.push(Round {
                recording_first,
                off,
                on,
            });
        }
    }
    Ok(Recorded {
        leader_p99_ratio: p99_ratio(&out, |l| l.leader),
        follower_p99_ratio: p99_ratio(&out, |l| l.follower),
        rounds: out,
        dropped_records: dropped,
        bytes,
    })
}

impl Recorded {
    /// The rounds' lateness p99 and the verdict, as table rows.
    pub fn table(&self) -> String {
        let mut out = format!(
            "recording's cost: {} rounds of a phase without and one with both daemons recording ({:.1} MB, {} records dropped)\n{:<22}{:>11}{:>11}{:>8}{:>14}{:>11}{:>8}\n",
            self.rounds.len(),
            self.bytes as f64 / 1e6,
            self.dropped_records,
            "lateness p99 (µs)",
            "leader off",
            "on",
            "ratio",
            "follower off",
            "on",
            "ratio"
        );
        for (i, r) in self.rounds.iter().enumerate() {
            out += &format!(
                "{:<22}{:>11}{:>11}{:>8}{:>14}{:>11}{:>8}\n",
                format!(
                    "round {} ({})",
                    i + 1,
                    if r.recording_first {
                        "on, off"
                    } else {
                        "off, on"
                    }
                ),
                cell(r.off.leader.p99),
                cell(r.on.leader.p99),
                ratio(r.on.leader.p99, r.off.leader.p99),
                cell(r.off.follower.p99),
                cell(r.on.follower.p99),
                ratio(r.on.follower.p99, r.off.follower.p99),
            );
        }
        let verdict = |x: Option<f64>| match x {
            Some(x) if x <= 1.0 + ALLOWED_INCREASE => format!("{x:.2}× (within 10 %)"),
            Some(x) => format!("{x:.2}× (NOT within 10 %)"),
            None => "—".into(),
        };
        out += &format!(
            "median of the rounds' p99, on ÷ off: leader {}, follower {}\n",
            verdict(self.leader_p99_ratio),
            verdict(self.follower_p99_ratio)
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round(off: f64, on: f64) -> Round {
        let s = |p99| Stat {
            p99: Some(p99),
            ..Stat::default()
        };
        Round {
            recording_first: false,
            off: Lateness {
                leader: s(off),
                follower: s(off),
            },
            on: Lateness {
                leader: s(on),
                follower: s(on),
            },
        }
    }

    #[test]
    fn the_ratio_is_of_the_medians_so_one_stalled_round_does_not_decide() {
        // Round 2's host stall (900 µs with recording) must not make the verdict.
        let rounds = [round(70.0, 72.0), round(75.0, 900.0), round(80.0, 77.0)];
        let r = p99_ratio(&rounds, |l| l.leader).unwrap();
        assert!((r - 77.0 / 75.0).abs() < 1e-12, "{r}");
        assert_eq!(median(vec![3.0, 1.0]), Some(2.0));
        assert_eq!(median(Vec::new()), None);
    }
}
