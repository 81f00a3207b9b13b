//! 001's qualitative findings of chapter 5 (and issue 9's model-mediated
//! claim), each checked against this run's cells: the outcome is computed
//! from the numbers, never assumed.

use super::cell::Cell;
use super::verdict::Verdict;
use serde::Serialize;
use std::collections::BTreeMap;

/// Whether a run reproduces a finding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// The numbers show it.
    Reproduced,
    /// The numbers contradict it.
    NotReproduced,
    /// Reported, not a yes/no claim.
    Reported,
    /// The cells it needs were not run.
    NotRun,
}

impl Outcome {
    /// `reproduced`, `not reproduced`, `reported`, `not run`.
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Reproduced => "reproduced",
            Outcome::NotReproduced => "NOT reproduced",
            Outcome::Reported => "reported",
            Outcome::NotRun => "not run",
        }
    }

    fn of(yes: bool) -> Self {
        if yes {
            Outcome::Reproduced
        } else {
            Outcome::NotReproduced
        }
    }
}

/// One finding, its outcome in this run and the numbers behind it.
#[derive(Debug, Clone, Serialize)]
pub struct Finding {
    /// What 001 (or issue 9) says.
    pub claim: &'static str,
    /// Whether this run shows it.
    pub outcome: Outcome,
    /// The cells' numbers it was decided on.
    pub evidence: String,
}

fn cell<'a>(cells: &'a [Cell], scheme: &str, env: &str, delay: f64) -> Option<&'a Cell> {
    cells
        .iter()
        .find(|c| c.scheme == scheme && c.environment == env && c.delay_ms == delay)
}

fn cell_at<'a>(cells: &'a [Cell], scheme: &str, like: &Cell) -> Option<&'a Cell> {
    cells.iter().find(|c| {
        c.scheme == scheme
            && c.environment == like.environment
            && c.delay_ms == like.delay_ms
            && c.loss == like.loss
    })
}

fn not_run(claim: &'static str, what: &str) -> Finding {
    Finding {
        claim,
        outcome: Outcome::NotRun,
        evidence: format!("needs {what}"),
    }
}

fn delay(d: Option<f64>) -> String {
    d.map_or("none up to 1000 ms".into(), |d| format!("{d:.0} ms"))
}

/// Check every finding against `cells` and the stability delays.
pub fn check(cells: &[Cell], stability: &BTreeMap<String, Option<f64>>) -> Vec<Finding> {
    vec![
        kfb_oscillates(cells),
        peb_feeds_back(cells),
        peb_drifts(cells),
        wave_stays_stable(stability),
        tsmcspo_passivity(cells),
        model_mediated(cells),
    ]
}

fn kfb_oscillates(cells: &[Cell]) -> Finding {
    const CLAIM: &str = "KFB oscillates against the stiff surface (001 §5.2.1, §5.5.1)";
    let kfb: Vec<&Cell> = cells
        .iter()
        .filter(|c| c.scheme == "kfb" && c.environment == "stiff")
        .collect();
    if kfb.is_empty() {
        return not_run(CLAIM, "kfb in the stiff environment");
    }
    let evidence = kfb
        .iter()
        .map(|c| format!("{} ms: {}", c.delay_ms, c.verdict.name()))
        .collect::<Vec<_>>()
        .join(", ");
    Finding {
        claim: CLAIM,
        outcome: Outcome::of(kfb.iter().any(|c| c.verdict != Verdict::Bounded)),
        evidence,
    }
}

fn peb_feeds_back(cells: &[Cell]) -> Finding {
    const CLAIM: &str = "PEB feeds back the slave's dynamics: in free motion the operator \
                         feels more than under KFB's force sensor (001 §5.1.1)";
    let (Some(p), Some(k)) = (
        cell(cells, "peb", "free", 0.0),
        cell(cells, "kfb", "free", 0.0),
    ) else {
        return not_run(CLAIM, "peb and kfb in free motion at 0 ms");
    };
    if k.verdict == Verdict::Diverged || p.verdict == Verdict::Diverged {
        return Finding {
            claim: CLAIM,
            outcome: Outcome::NotRun,
            evidence: format!(
                "peb {}, kfb {} in free motion: no force comparison",
                p.verdict.name(),
                k.verdict.name()
            ),
        };
    }
    Finding {
        claim: CLAIM,
        outcome: Outcome::of(p.force_rmse > k.force_rmse),
        evidence: format!(
            "free, 0 ms: force RMS error peb {:.2} N·m vs kfb {:.2} N·m",
            p.force_rmse, k.force_rmse
        ),
    }
}

fn peb_drifts(cells: &[Cell]) -> Finding {
    const CLAIM: &str = "PEB's velocity-PI form (eq 4.3) drifts: in most cells the true error \
                         left at rest exceeds the PD form's by 2× and 1 mm (001 Figs 5.5, 5.10)";
    let pairs: Vec<(&Cell, &Cell)> = cells
        .iter()
        .filter(|c| c.scheme == "peb-velocity-pi")
        .filter_map(|v| cell_at(cells, "peb", v).map(|p| (v, p)))
        .collect();
    if pairs.is_empty() {
        return not_run(CLAIM, "peb-velocity-pi and peb in the same cells");
    }
    let drifts = |(v, p): &(&Cell, &Cell)| {
        v.fault.is_none()
            && v.final_error_true > (2.0 * p.final_error_true).max(p.final_error_true + 1e-3)
    };
    let evidence = pairs
        .iter()
        .map(|(v, p)| {
            format!(
                "{} {} ms loss {}: {:.1} vs {:.1} mm",
                v.environment,
                v.delay_ms,
                v.loss,
                v.final_error_true * 1e3,
                p.final_error_true * 1e3
            )
        })
        .collect::<Vec<_>>()
        .join("; ");
    Finding {
        claim: CLAIM,
        outcome: Outcome::of(2 * pairs.iter().filter(|p| drifts(p)).count() > pairs.len()),
        evidence: format!("final true error velocity-PI vs PD: {evidence}"),
    }
}

fn wave_stays_stable(stability: &BTreeMap<String, Option<f64>>) -> Finding {
    const CLAIM: &str = "wave variables stay stable under delay where PEB and KFB lose \
                         stability as the delay grows (001 §5.5.1, §1.5.6)";
    let (Some(w), Some(p), Some(k)) = (
        stability.get("wave"),
        stability.get("peb"),
        stability.get("kfb"),
    ) else {
        return not_run(CLAIM, "the stability search of wave, peb and kfb");
    };
    let later = |a: &Option<f64>, b: &Option<f64>| match (a, b) {
        (None, Some(_)) => true,
        (Some(a), Some(b)) => a > b,
        _ => false,
    };
    Finding {
        claim: CLAIM,
        outcome: Outcome::of(later(w, p) && later(w, k)),
        evidence: format!(
            "first unstable delay: wave {}, peb {}, kfb {}",
            delay(*w),
            delay(*p),
            delay(*k)
        ),
    }
}

fn tsmcspo_passivity(cells: &[Cell]) -> Finding {
    const CLAIM: &str = "TSMCSPO-impedance under 50 ms delay, without and with the passivity \
                         controller (issue 9)";
    let rows: Vec<String> = ["free", "compliant", "stiff"]
        .iter()
        .filter_map(|env| {
            let a = cell(cells, "tsmcspo-impedance", env, 50.0)?;
            let b = cell(cells, "tsmcspo-impedance+pc", env, 50.0)?;
            Some(format!(
                "{env}: {} / {}, energy min {:.3} / {:.3} J, true error rms {:.1} / {:.1} mm, \
                 force rms {:.1} / {:.1} N·m",
                a.verdict.name(),
                b.verdict.name(),
                a.energy_min_j,
                b.energy_min_j,
                a.position_rmse_true * 1e3,
                b.position_rmse_true * 1e3,
                a.force_rmse,
                b.force_rmse
            ))
        })
        .collect();
    if rows.is_empty() {
        return not_run(CLAIM, "tsmcspo-impedance and tsmcspo-impedance+pc at 50 ms");
    }
    Finding {
        claim: CLAIM,
        outcome: Outcome::Reported,
        evidence: format!("without / with: {}", rows.join("; ")),
    }
}

fn model_mediated(cells: &[Cell]) -> Finding {
    const CLAIM: &str = "model-mediated at 200 ms and 1 s is bounded, and its force error on \
                         the compliant lid is below wave variables' at the same delay (issue 9)";
    let mut ok = true;
    let mut rows = Vec::new();
    for d in [200.0, 1000.0] {
        let (Some(m), Some(w)) = (
            cell(cells, "model-mediated", "compliant", d),
            cell(cells, "wave", "compliant", d),
        ) else {
            return not_run(
                CLAIM,
                "model-mediated and wave on the lid at 200 and 1000 ms",
            );
        };
        ok &= m.verdict == Verdict::Bounded && m.force_rmse < w.force_rmse;
        rows.push(format!(
            "{d:.0} ms: model-mediated {} {:.2} N·m, wave {} {:.2} N·m",
            m.verdict.name(),
            m.force_rmse,
            w.verdict.name(),
            w.force_rmse
        ));
    }
    Finding {
        claim: CLAIM,
        outcome: Outcome::of(ok),
        evidence: rows.join("; "),
    }
}
