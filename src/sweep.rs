//! `teleop sim --sweep`: every scenario over a grid of plant-versus-model
//! errors, each cell judged bounded, fault (with its cause) or diverged.
//!
//! A cell is one scenario run with one value per axis of the [`Grid`], applied through the
//! configuration's `[mismatch]` section (the true value is the nominal one
//! times `1 + x`), so a cell runs exactly what `teleop sim --config` would.
//! Cells are numbered in a fixed order; `--shard K/N` runs the cells whose
//! index `i` has `i mod N = K − 1`, and [`merge`] joins the shards' JSON
//! outputs back into one table. The cells of a shard are spread over worker
//! threads pulling the next index from a shared counter: plain
//! `std::thread::scope`, because a cell is a whole simulation (0.3-1 s), so
//! there is nothing for a work-stealing pool such as rayon to balance that a
//! counter does not, and no dependency is added for one loop.

use crate::config::SimConfig;
use crate::report::Report;
use crate::scenario;
use crate::sim::Setup;
use serde::{Deserialize, Serialize};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// Max |leader − follower| (deg) on any joint beyond which a run that did not
/// fault counts as diverged. Ten times 000's worst reported error (1.53°,
/// base): no controller that tracks is anywhere near it.
pub const DIVERGED_DEG: f64 = 15.0;

/// The grid: the levels of every axis and the scenarios. Mismatch levels are
/// fractions (`-0.3` = the true plant 30 % below `[plant]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// Scenario names.
    pub scenarios: Vec<String>,
    /// `mismatch.inertia` levels (masses and inertias of both arms).
    pub inertia: Vec<f64>,
    /// `mismatch.damping` levels (viscous damping of both arms).
    pub damping: Vec<f64>,
    /// `mismatch.bulk_modulus` levels (oil stiffness vs the force loop's model).
    pub bulk_modulus: Vec<f64>,
    /// `mismatch.flow_gain` levels (valve flow gain vs the force loop's model).
    pub flow_gain: Vec<f64>,
    /// `mismatch.payload_kg` levels: a mass at the tool for the whole run (kg).
    pub payload_kg: Vec<f64>,
}

impl Grid {
    /// The default grid of `teleop sim --sweep`: the ranges of issue 6
    /// (inertia ±30 %, damping ±50 %, bulk modulus ±40 %, flow gain ±20 %,
    /// payload 0 … 20 kg) at their ends, plus the middle point on the two axes
    /// that decided stability (inertia, bulk modulus), over every scenario.
    /// 72 plants × 7 scenarios keeps the sweep within 2 minutes on 2 cores.
    pub fn standard() -> Self {
        Self {
            scenarios: scenario::all().iter().map(|s| s.name.to_string()).collect(),
            inertia: vec![-0.3, 0.0, 0.3],
            damping: vec![-0.5, 0.5],
            bulk_modulus: vec![-0.4, 0.0, 0.4],
            flow_gain: vec![-0.2, 0.2],
            payload_kg: vec![0.0, 20.0],
        }
    }

    /// The corners of the same ranges without the payload axis, for tests
    /// and quick looks.
    pub fn corners() -> Self {
        Self {
            inertia: vec![-0.3, 0.3],
            bulk_modulus: vec![-0.4, 0.4],
            payload_kg: vec![0.0],
            ..Self::standard()
        }
    }

    /// Every cell, in index order (scenario outermost, payload innermost).
    pub fn cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for s in &self.scenarios {
            for &inertia in &self.inertia {
                for &damping in &self.damping {
                    for &bulk_modulus in &self.bulk_modulus {
                        for &flow_gain in &self.flow_gain {
                            for &payload_kg in &self.payload_kg {
                                out.push(Cell {
                                    index: out.len(),
                                    scenario: s.clone(),
                                    inertia,
                                    damping,
                                    bulk_modulus,
                                    flow_gain,
                                    payload_kg,
                                });
                            }
                        }
                    }
                }
            }
        }
        out
    }
}

/// One cell of the grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Position in [`Grid::cells`].
    pub index: usize,
    /// Scenario name.
    pub scenario: String,
    /// `mismatch.inertia`.
    pub inertia: f64,
    /// `mismatch.damping`.
    pub damping: f64,
    /// `mismatch.bulk_modulus`.
    pub bulk_modulus: f64,
    /// `mismatch.flow_gain`.
    pub flow_gain: f64,
    /// Payload (kg).
    pub payload_kg: f64,
}

impl Cell {
    /// The configuration of this cell: `base` with the cell's `[mismatch]`.
    ///
    /// # Errors
    /// A message if the cell asks for something the plant cannot do.
    pub fn config(&self, base: &SimConfig) -> Result<SimConfig, String> {
        let mut cfg = base.clone();
        cfg.mismatch.inertia = self.inertia;
        cfg.mismatch.damping = self.damping;
        cfg.mismatch.bulk_modulus = self.bulk_modulus;
        cfg.mismatch.flow_gain = self.flow_gain;
        cfg.mismatch.payload_kg = self.payload_kg;
        cfg.validate("<sweep>").map_err(|e| e.to_string())?;
        Ok(cfg)
    }
}

/// How a cell ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// Ran to the end with every joint within [`DIVERGED_DEG`].
    Bounded,
    /// A station went to its safe state (the cause is recorded).
    Fault,
    /// Ran to the end, but a joint's error exceeded [`DIVERGED_DEG`].
    Diverged,
}

/// The result of one cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    /// The cell.
    #[serde(flatten)]
    pub cell: Cell,
    /// How it ended.
    pub verdict: Verdict,
    /// Why it faulted (or could not run), with the simulated time.
    pub cause: Option<String>,
    /// Max |leader − follower| per joint (deg); absent after a fault.
    pub max_error_deg: Option<[f64; 3]>,
    /// Mean |leader − follower| per joint (deg); absent after a fault.
    pub mean_error_deg: Option<[f64; 3]>,
    /// RMSE of τ̂_e over the contact phase (N·m); contact scenarios only.
    pub estimate_rmse_nm: Option<f64>,
    /// That RMSE over the peak true contact torque.
    pub estimate_relative_rmse: Option<f64>,
}

impl CellResult {
    fn from_report(cell: Cell, r: &Report) -> Self {
        let max = [0, 1, 2].map(|j| r.joints[j].max_abs_error_deg);
        let mean = [0, 1, 2].map(|j| r.joints[j].mean_abs_error_deg);
        let worst = max.iter().fold(0.0f64, |a, &b| a.max(b));
        let verdict = if worst.is_finite() && worst <= DIVERGED_DEG {
            Verdict::Bounded
        } else {
            Verdict::Diverged
        };
        let rt = r.reaction_torque.as_ref();
        Self {
            cell,
            verdict,
            cause: None,
            max_error_deg: Some(max),
            mean_error_deg: Some(mean),
            estimate_rmse_nm: rt.map(|t| t.rmse_nm),
            estimate_relative_rmse: rt.map(|t| t.relative_rmse),
        }
    }

    fn fault(cell: Cell, cause: String) -> Self {
        Self {
            cell,
            verdict: Verdict::Fault,
            cause: Some(cause),
            max_error_deg: None,
            mean_error_deg: None,
            estimate_rmse_nm: None,
            estimate_relative_rmse: None,
        }
    }
}

/// Run one cell on the configuration `base`.
pub fn run_cell(base: &SimConfig, cell: Cell) -> CellResult {
    let Some(sc) = scenario::find(&cell.scenario) else {
        let cause = format!("unknown scenario {:?}", cell.scenario);
        return CellResult::fault(cell, cause);
    };
    let outcome = cell.config(base).and_then(|cfg| {
        let setup = Setup::new(&cfg, &sc, "<sweep>").map_err(|e| e.to_string())?;
        setup.run(&sc, false).map_err(|e| e.to_string())
    });
    match outcome {
        Ok((report, _)) => CellResult::from_report(cell, &report),
        Err(cause) => CellResult::fault(cell, cause),
    }
}

/// Which part of the grid a process runs: cells with `index mod count = part − 1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 1-based part.
    pub part: usize,
    /// Number of parts.
    pub count: usize,
}

impl Shard {
    /// The whole grid.
    pub const ALL: Self = Self { part: 1, count: 1 };

    /// Parse `K/N` with `1 ≤ K ≤ N`.
    ///
    /// # Errors
    /// A message naming what is wrong.
    pub fn parse(s: &str) -> Result<Self, String> {
        let bad = || format!("--shard {s:?}: expected K/N with 1 <= K <= N (e.g. 2/4)");
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let part: usize = k.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if part == 0 || part > count {
            return Err(bad());
        }
        Ok(Self { part, count })
    }

    fn holds(&self, index: usize) -> bool {
        index % self.count == self.part - 1
    }
}

/// What `teleop sim --sweep --json` prints, and what `--merge` reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepOutput {
    /// The whole grid (every shard carries it, so shards can be checked).
    pub grid: Grid,
    /// `follower.controller` of the run.
    pub controller: String,
    /// `follower.estimator` of the run.
    pub estimator: String,
    /// Shards this output holds (one, or several after a merge).
    pub shards: Vec<Shard>,
    /// Cells run, in index order.
    pub cells: Vec<CellResult>,
    /// Wall-clock time (s), summed over merged shards.
    pub wall_seconds: f64,
}

/// `f` over `items` on `threads` worker threads pulling the next index from a
/// shared counter; results in the order of `items`.
pub fn par_map<T: Sync, R: Send>(
    items: &[T],
    threads: usize,
    f: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let done = Mutex::new(Vec::with_capacity(items.len()));
    std::thread::scope(|s| {
        for _ in 0..threads.clamp(1, items.len().max(1)) {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(item) = items.get(i) else { break };
                let r = f(item);
                done.lock().unwrap_or_else(|e| e.into_inner()).push((i, r));
            });
        }
    });
    let mut out = done.into_inner().unwrap_or_else(|e| e.into_inner());
    out.sort_by_key(|(i, _)| *i);
    out.into_iter().map(|(_, r)| r).collect()
}

/// Run the cells of `shard` on `threads` workers; `progress` is called after
/// every cell with a one-line message.
pub fn run(
    base: &SimConfig,
    grid: &Grid,
    shard: Shard,
    threads: usize,
    progress: &(dyn Fn(&str) + Sync),
) -> SweepOutput {
    let started = Instant::now();
    let todo: Vec<Cell> = grid
        .cells()
        .into_iter()
        .filter(|c| shard.holds(c.index))
        .collect();
    let n_todo = todo.len();
    let done = AtomicUsize::new(0);
    let cells = par_map(&todo, threads, |cell| {
        let r = run_cell(base, cell.clone());
        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
        let t = started.elapsed().as_secs_f64();
        let eta = t / n as f64 * (n_todo - n) as f64;
        progress(&format!(
            "[{n}/{n_todo}] {t:.0} s, ~{eta:.0} s left: {}",
            progress_line(&r)
        ));
        r
    });
    SweepOutput {
        grid: grid.clone(),
        controller: base.follower.controller.to_string(),
        estimator: base.follower.estimator.to_string(),
        shards: vec![shard],
        cells,
        wall_seconds: started.elapsed().as_secs_f64(),
    }
}

fn progress_line(r: &CellResult) -> String {
    let c = &r.cell;
    let what = match (&r.verdict, &r.max_error_deg) {
        (Verdict::Fault, _) => format!("FAULT {}", r.cause.as_deref().unwrap_or("")),
        (v, Some(m)) => format!(
            "{v:?} max|e| {:.3} deg",
            m.iter().fold(0.0f64, |a, &b| a.max(b))
        ),
        (v, None) => format!("{v:?}"),
    };
    format!(
        "#{} {} J{:+.0}% D{:+.0}% β{:+.0}% Kv{:+.0}% {} kg: {what}",
        c.index,
        c.scenario,
        c.inertia * 100.0,
        c.damping * 100.0,
        c.bulk_modulus * 100.0,
        c.flow_gain * 100.0,
        c.payload_kg
    )
}

/// Join shard outputs of the same grid, controller and estimator.
///
/// # Errors
/// A message if there is nothing to merge, the outputs disagree on the grid
/// or the controller, or two outputs hold the same cell.
pub fn merge(parts: Vec<SweepOutput>) -> Result<SweepOutput, String> {
    let mut it = parts.into_iter();
    let mut all = it.next().ok_or("nothing to merge")?;
    for p in it {
        if p.grid != all.grid {
            return Err("the outputs were run on different grids".into());
        }
        if (&p.controller, &p.estimator) != (&all.controller, &all.estimator) {
            return Err(format!(
                "the outputs were run with different controllers: {}/{} and {}/{}",
                all.controller, all.estimator, p.controller, p.estimator
            ));
        }
        all.shards.extend(p.shards);
        all.cells.extend(p.cells);
        all.wall_seconds += p.wall_seconds;
    }
    all.cells.sort_by_key(|c| c.cell.index);
    if let Some(w) = all
        .cells
        .windows(2)
        .find(|w| w[0].cell.index == w[1].cell.index)
    {
        return Err(format!(
            "cell {} is in more than one output",
            w[0].cell.index
        ));
    }
    Ok(all)
}

impl SweepOutput {
    /// Number of cells per verdict: (bounded, fault, diverged).
    pub fn counts(&self) -> (usize, usize, usize) {
        let n = |v| self.cells.iter().filter(|c| c.verdict == v).count();
        (n(Verdict::Bounded), n(Verdict::Fault), n(Verdict::Diverged))
    }

    /// The human-readable table: one line per cell, then a summary.
    pub fn table(&self) -> String {
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "sweep: controller {}, estimator {}; true = [plant] × (1 + x), [nominal] unchanged; max|e| in deg, RMSE of τ̂_e over the contact phase",
            self.controller, self.estimator
        );
        let _ = writeln!(
            s,
            "{:>4} {:<11} {:>6} {:>6} {:>6} {:>6} {:>5} | {:>7} {:>7} {:>7} | {:>14} | verdict",
            "cell", "scenario", "J", "D", "β", "Kv", "kg", "base", "link2", "ee", "RMSE N·m (%)"
        );
        let pct = |x: f64| format!("{:+.0}%", x * 100.0);
        for r in &self.cells {
            let c = &r.cell;
            let e = r
                .max_error_deg
                .map(|m| m.map(|v| format!("{v:.3}")))
                .unwrap_or_else(|| ["-".into(), "-".into(), "-".into()]);
            let rmse = match (r.estimate_rmse_nm, r.estimate_relative_rmse) {
                (Some(a), Some(b)) => format!("{a:.1} ({:.1}%)", b * 100.0),
                _ => "-".into(),
            };
            let verdict = match (&r.verdict, &r.cause) {
                (Verdict::Fault, Some(c)) => format!("fault: {c}"),
                (Verdict::Bounded, _) => "bounded".into(),
                (Verdict::Diverged, _) => "diverged".into(),
                (Verdict::Fault, None) => "fault".into(),
            };
            let _ = writeln!(
                s,
                "{:>4} {:<11} {:>6} {:>6} {:>6} {:>6} {:>5} | {:>7} {:>7} {:>7} | {:>14} | {verdict}",
                c.index,
                c.scenario,
                pct(c.inertia),
                pct(c.damping),
                pct(c.bulk_modulus),
                pct(c.flow_gain),
                c.payload_kg,
                e[0],
                e[1],
                e[2],
                rmse
            );
        }
        let (b, f, d) = self.counts();
        let total = self.grid.cells().len();
        let _ = writeln!(
            s,
            "\n{} of {total} cells run ({} shard(s)), {:.1} s of worker wall time: {b} bounded, {f} fault, {d} diverged",
            self.cells.len(),
            self.shards.len(),
            self.wall_seconds
        );
        if let Some(w) = self
            .cells
            .iter()
            .filter(|c| c.verdict == Verdict::Bounded)
            .filter_map(|c| Some((c.max_error_deg?, c)))
            .max_by(|a, b| max3(&a.0).total_cmp(&max3(&b.0)))
        {
            let _ = writeln!(
                s,
                "worst bounded cell: #{} {} with max|e| {:.3} deg",
                w.1.cell.index,
                w.1.cell.scenario,
                max3(&w.0)
            );
        }
        s
    }
}

fn max3(m: &[f64; 3]) -> f64 {
    m.iter().fold(0.0f64, |a, &b| a.max(b))
}
