//! `teleop compare --system crs-a465`: the 6-DOF comparison table of 001's
//! system, every crs-* scenario (free motion, compliant box lid, writing on
//! a stiff surface; the link's own delay and 50 ms each way), one row per
//! scheme and scenario. The rows so far: the sensorless TSMCSPO of issue 10
//! (per-joint TSMCSPO on the A465, the SPO's `τ̂_e` through the damped
//! `J^{−T}`, no force sensor at the tool). The Cartesian KFB (with its
//! force sensor), PEB and wave forms are not implemented yet: the table
//! says so rather than leave them out silently.

use crate::cartesian_sim::{CartesianReport, Setup};
use crate::config::SimConfig;
use anyhow::Result;
use serde::Serialize;
use teleop_runtime::cartesian::scenario::{self, Surface};

/// The schemes of 001 chapter 4 in Cartesian form that are not in the table yet.
pub const MISSING: [&str; 3] = ["kfb (force sensor)", "peb", "wave"];

/// One row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The scheme.
    pub scheme: &'static str,
    /// `free`, `lid` or `stiff`.
    pub environment: &'static str,
    /// One-way delay each way (ms); `None`: `[sim_link]`'s.
    pub delay_ms: Option<f64>,
    /// The run's report.
    pub report: CartesianReport,
}

/// The table's rows for the configuration `base`, scenarios in parallel on
/// up to `threads` threads.
///
/// # Errors
/// A configuration error of a scenario's set-up.
pub fn rows(base: &SimConfig, threads: usize) -> Result<Vec<Row>> {
    let all = scenario::all();
    let threads = threads.clamp(1, all.len());
    let results: Vec<Result<Row>> = std::thread::scope(|s| {
        let chunks: Vec<_> = all.chunks(all.len().div_ceil(threads)).collect();
        let handles: Vec<_> = chunks
            .into_iter()
            .map(|chunk| {
                s.spawn(move || {
                    chunk
                        .iter()
                        .map(|sc| {
                            let report = Setup::new(base, sc, "<compare>")?.run(sc);
                            eprintln!(
                                "compare 6-DOF: {} done ({:.1} s)",
                                sc.name, report.wall_seconds
                            );
                            Ok(Row {
                                scheme: "tsmcspo (sensorless)",
                                environment: match sc.surface {
                                    Surface::Free => "free",
                                    Surface::BoxLid => "lid",
                                    Surface::Table => "stiff",
                                },
                                delay_ms: sc.delay_ms,
                                report,
                            })
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| {
                h.join()
                    .unwrap_or_else(|_| vec![Err(anyhow::anyhow!("a worker panicked"))])
            })
            .collect()
    });
    results.into_iter().collect()
}

/// The table as text.
pub fn table(rows: &[Row]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "6-DOF comparison (CRS A465 + twin pantograph, 001 chapter 5), lockstep simulation"
    );
    let _ = writeln!(
        s,
        "{:<21} {:<6} {:>6} | {:>9} {:>9} {:>9} | {:>8} {:>8} {:>9} | fault",
        "scheme", "env", "delay", "max mm", "mean mm", "max deg", "F peak N", "RMSE N", "RMSE/peak"
    );
    for r in rows {
        let t = &r.report.tracking;
        let delay = r
            .delay_ms
            .map_or("link".to_string(), |d| format!("{d:.0} ms"));
        let (peak, rmse, pct) =
            r.report
                .force
                .map_or(("-".to_string(), "-".to_string(), "-".to_string()), |f| {
                    (
                        format!("{:.1}", f.peak_true_n),
                        format!("{:.2}", f.rmse_n),
                        format!("{:.1}%", f.rmse_percent_of_peak),
                    )
                });
        let _ = writeln!(
            s,
            "{:<21} {:<6} {:>6} | {:>9.3} {:>9.3} {:>9.3} | {:>8} {:>8} {:>9} | {}",
            r.scheme,
            r.environment,
            delay,
            t.max_position_mm,
            t.mean_position_mm,
            t.max_orientation_deg,
            peak,
            rmse,
            pct,
            r.report.fault.as_deref().unwrap_or("-")
        );
    }
    let _ = writeln!(
        s,
        "(tracking: the true tool against its reference after the clutch, engaged and out of contact; force: the sensorless estimate −J^-T τ̂_e against the simulated true contact force over the scenario's contact window; \"link\": [sim_link]'s delay, 1 ms by default)"
    );
    let _ = writeln!(
        s,
        "not in the table yet: the Cartesian forms of {} (001 Figures 4.3-4.6)",
        MISSING.join(", ")
    );
    s
}

/// `teleop compare --system crs-a465`.
///
/// # Errors
/// A configuration error, or JSON output failing.
pub fn run(base: &SimConfig, threads: usize, json: bool) -> Result<()> {
    let rows = rows(base, threads)?;
    if json {
        let v = serde_json::json!({ "rows": rows, "missing": MISSING });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{}", table(&rows));
    }
    Ok(())
}
