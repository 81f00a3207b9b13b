//! `teleop compare --system crs-a465`: the 6-DOF comparison table of 001's
//! system, every crs-* scenario (free motion, compliant box lid, writing on
//! a stiff surface; the link's own delay and 50 ms each way) under every
//! scheme of the 6-DOF system: the sensorless TSMCSPO of issue 10 (per-joint
//! TSMCSPO on the A465, the SPO's `τ̂_e` through the damped `J^{−T}`, no
//! force sensor at the tool), 001's KFB with its simulated wrist
//! force/torque sensor (eq 4.1), PEB in its velocity-PI and
//! position-corrected forms (eq 4.3) and wave variables (eqs 4.4-4.5). Each
//! row is one `teleop sim --scenario crs-…` run with `scheme` set (the same
//! `teleop_runtime::cartesian` assembly); the nominal model is identified
//! once per start pose and shared by the schemes.

use crate::cartesian_sim::{CartesianReport, Setup};
use crate::config::{Device, Robot, SimConfig};
use anyhow::Result;
use serde::Serialize;
use teleop_control::cartesian::scheme::CartesianScheme;
use teleop_control::scheme::bilateral::{PebVariant, Scheme};
use teleop_control::scheme::peb::PebForm;
use teleop_runtime::cartesian::scenario::{self, CartesianScenario, Surface};
use teleop_runtime::cartesian::setup;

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

/// `base` as the configuration of the 6-DOF system under `scheme`: `robot`,
/// `device`, `scheme` and `[schemes.peb] form` set, the rest `base`'s.
pub fn config_for(base: &SimConfig, scheme: CartesianScheme) -> SimConfig {
    let mut cfg = base.clone();
    cfg.robot = Robot::CrsA465;
    cfg.device = Device::TwinPantograph;
    cfg.scheme = match scheme {
        CartesianScheme::TsmcspoImpedance => Scheme::TsmcspoImpedance,
        CartesianScheme::Kfb => Scheme::Kfb,
        CartesianScheme::Peb(_) => Scheme::Peb,
        CartesianScheme::Wave => Scheme::Wave,
    };
    match scheme {
        CartesianScheme::Peb(PebForm::VelocityPi) => cfg.schemes.peb.form = PebVariant::VelocityPi,
        CartesianScheme::Peb(PebForm::PositionCorrected) => {
            cfg.schemes.peb.form = PebVariant::PositionCorrected;
        }
        _ => {}
    }
    cfg
}

fn environment(sc: &CartesianScenario) -> &'static str {
    match sc.surface {
        Surface::Free => "free",
        Surface::BoxLid => "lid",
        Surface::Table => "stiff",
    }
}

/// The table's rows for the configuration `base`, one per scheme of
/// `schemes` and scenario, the runs in parallel on up to `threads` threads.
///
/// # Errors
/// A configuration error of a scenario's set-up (e.g. `[schemes]` gains of
/// the 3-DOF system in `base`).
pub fn rows(base: &SimConfig, schemes: &[CartesianScheme], threads: usize) -> Result<Vec<Row>> {
    let scenarios = scenario::all();
    // The nominal model per start pose (free motion starts higher than the
    // contact scenarios), identified once on the default scheme's set-up.
    let cfg0 = config_for(base, CartesianScheme::TsmcspoImpedance);
    let mut nominals = Vec::new();
    for sc in &scenarios {
        let q0 = setup::slave_start(&cfg0, sc, "<compare>")?;
        if !nominals.iter().any(|(q, _)| *q == q0) {
            let n = setup::nominal(&cfg0, &setup::truth(), &q0)
                .map_err(|m| anyhow::anyhow!("cartesian.identification: {m}"))?;
            nominals.push((q0, n));
        }
    }
    let jobs: Vec<(CartesianScheme, &CartesianScenario)> = schemes
        .iter()
        .flat_map(|&s| scenarios.iter().map(move |sc| (s, sc)))
        .collect();
    let threads = threads.clamp(1, jobs.len().max(1));
    let run = |(scheme, sc): &(CartesianScheme, &CartesianScenario)| -> Result<Row> {
        let cfg = config_for(base, *scheme);
        let q0 = setup::slave_start(&cfg, sc, "<compare>")?;
        let nominal = nominals
            .iter()
            .find(|(q, _)| *q == q0)
            .map(|(_, n)| *n)
            .ok_or_else(|| anyhow::anyhow!("no nominal model for {}", sc.name))?;
        let report = Setup::on(&cfg, sc, nominal, "<compare>")?.run(sc);
        eprintln!(
            "compare 6-DOF: {} {} done ({:.1} s)",
            scheme.name(),
            sc.name,
            report.wall_seconds
        );
        Ok(Row {
            scheme: scheme.name(),
            environment: environment(sc),
            delay_ms: sc.delay_ms,
            report,
        })
    };
    let results: Vec<Result<Row>> = std::thread::scope(|s| {
        let run = &run;
        let handles: Vec<_> = jobs
            .chunks(jobs.len().div_ceil(threads).max(1))
            .map(|chunk| s.spawn(move || chunk.iter().map(run).collect::<Vec<_>>()))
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
        "{:<20} {:<5} {:>6} | {:>8} {:>8} {:>8} | {:>7} {:>7} {:>9} {:>8} | fault",
        "scheme",
        "env",
        "delay",
        "max mm",
        "mean mm",
        "max deg",
        "peak N",
        "RMSE N",
        "RMSE/peak",
        "SPO/peak"
    );
    for r in rows {
        let t = &r.report.tracking;
        let delay = r
            .delay_ms
            .map_or("link".to_string(), |d| format!("{d:.0} ms"));
        let dash = || "-".to_string();
        let (peak, rmse, pct, spo) = r
            .report
            .force
            .map_or((dash(), dash(), dash(), dash()), |f| {
                (
                    format!("{:.1}", f.peak_true_n),
                    format!("{:.2}", f.rmse_n),
                    format!("{:.1}%", f.rmse_percent_of_peak),
                    format!("{:.1}%", f.spo_rmse_percent_of_peak),
                )
            });
        let _ = writeln!(
            s,
            "{:<20} {:<5} {:>6} | {:>8.3} {:>8.3} {:>8.3} | {:>7} {:>7} {:>9} {:>8} | {}",
            r.scheme,
            r.environment,
            delay,
            t.max_position_mm,
            t.mean_position_mm,
            t.max_orientation_deg,
            peak,
            rmse,
            pct,
            spo,
            r.report.fault.as_deref().unwrap_or("-")
        );
    }
    let _ = writeln!(s, "{FOOTER}");
    s
}

/// What each column of [`table`] measures.
pub const FOOTER: &str = "(tracking: the true tool against its reference after the clutch, engaged and out of contact, button up. \
force, over the scenario's contact window, against the simulated true contact force: \
peak N its peak; RMSE N and RMSE/peak the force each scheme sends up to the master: \
tsmcspo the sensorless estimate -J^-T tau_e (no sensor at the tool), \
kfb the simulated wrist force/torque sensor's reading ([cartesian.sensor]: bias, noise, 100 Hz), \
peb and wave -F_s, the slave controller's own force; \
SPO/peak: the SPO's sensorless estimate, which observes under every scheme, against the same truth. \
\"link\": [sim_link]'s delay, 1 ms by default)";

/// `teleop compare --system crs-a465`.
///
/// # Errors
/// A configuration error, or JSON output failing.
pub fn run(base: &SimConfig, threads: usize, json: bool) -> Result<()> {
    let rows = rows(base, &CartesianScheme::ALL, threads)?;
    if json {
        let v = serde_json::json!({ "rows": rows, "footer": FOOTER });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        print!("{}", table(&rows));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_scheme_maps_to_a_configuration_that_selects_it() {
        let base = SimConfig::default();
        for s in CartesianScheme::ALL {
            let cfg = config_for(&base, s);
            cfg.validate("<t>").unwrap();
            assert_eq!(cfg.cartesian_scheme("<t>").unwrap(), s);
        }
    }
}
