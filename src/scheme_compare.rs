//! `teleop compare`: the scheme comparison of 001 chapter 5. Every scheme
//! variant × environment (`free`, `compliant`: 001 §5.1's box lid,
//! `stiff`: §5.2's writing on a rigid surface) × delay runs in simulated
//! time through `teleop sim`'s [`crate::sim::Setup`] on all cores; then a
//! stability delay search per scheme, and 001's qualitative findings
//! checked against the numbers ([`findings`]). `--system crs-a465` runs
//! 001's 6-DOF system instead ([`six`]) through the same search
//! ([`search`]), verdict rule and findings.

pub mod cell;
pub mod figures;
pub mod findings;
pub mod output;
pub mod six;
pub mod verdict;

use crate::config::SimConfig;
use crate::sweep::par_map;
use anyhow::{bail, Context, Result};
use cell::{Cell, CellSpec, Trace, Variant};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;
use teleop_runtime::cartesian::scenario::Surface;

/// `teleop compare`'s options.
#[derive(clap::Args, Debug)]
pub struct CompareArgs {
    /// The system: hydraulic-3dof (the default: every scheme on the 3-DOF arm) or crs-a465 (the 6-DOF table of `scheme_compare::six`, its stability delay search and findings; only --config, --threads, --json, --search-environment and --no-search apply).
    #[arg(long)]
    pub system: Option<String>,
    /// Scheme variants, comma-separated: scheme names (`tsmcspo-impedance`, `peb`, `kfb`, `four-channel`, `wave`, `wave-integral`, `csm`, `model-mediated`), `peb-velocity-pi`, `peb-position-corrected`, each optionally with `+pc` (passivity controller on). Default: every scheme, `peb-velocity-pi` and `tsmcspo-impedance+pc`.
    #[arg(long, value_delimiter = ',')]
    pub schemes: Vec<String>,
    /// One-way delays of each direction (ms), comma-separated, each once, 0 ..= 1000.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 50.0], allow_hyphen_values = true)]
    pub delays: Vec<f64>,
    /// Environments, comma-separated, each once: free, compliant, stiff. The findings' own cells (PEB's drift in free motion with loss, model-mediated and wave on the compliant lid at 200 and 1000 ms) run whatever this lists.
    #[arg(long, value_delimiter = ',', default_values_t = ["free".to_string(), "compliant".to_string(), "stiff".to_string()])]
    pub environments: Vec<String>,
    /// Fraction of packets lost each way (independent), 0 ..= 0.95.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub loss: f64,
    /// Environment of the stability delay search (free, compliant, stiff).
    #[arg(long, default_value = "stiff")]
    pub search_environment: String,
    /// Skip the stability delay search (and the findings that need it).
    #[arg(long)]
    pub no_search: bool,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
    /// Directory for `--plot`'s figures and `compare.json` (default ./compare-out).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Draw each cell's position error and force traces (cf. 001 Figs 5.3-5.25) into --out.
    #[arg(long)]
    pub plot: bool,
    /// TOML configuration the cells start from (default: the built-in defaults, whose scheme gains are tuned on the 3-DOF arm).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Cut every scenario to this many seconds (quick looks and tests), at least 0.1.
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
}

/// Delays (ms) of the stability search, in the order they are tried.
pub const SEARCH_DELAYS_MS: [f64; 10] = [
    0.0, 10.0, 25.0, 50.0, 100.0, 200.0, 350.0, 500.0, 750.0, 1000.0,
];

/// The stability search's rule, as the output states it.
pub const SEARCH_RULE: &str = "per scheme, the smallest delay of 0, 10, 25, 50, 100, 200, \
350, 500, 750, 1000 ms (each way, tried in that order) at which its cell in the search \
environment is not bounded; null if it is bounded at every one up to 1000 ms.";

/// Packet loss of the extra PEB cells (both forms, free motion, 0 ms) that
/// the drift finding also looks at: 001 blames the drift on integrating
/// velocities, which a lost velocity sample makes visible.
pub const DRIFT_LOSS: f64 = 0.05;

/// Extra cells the findings need beyond the grid: both PEB forms in free
/// motion with [`DRIFT_LOSS`], and model-mediated and wave on the compliant
/// lid at 200 and 1000 ms (each when the variant is among those run).
fn extra_specs(variants: &[Variant], loss: f64) -> Vec<CellSpec> {
    let mut out = Vec::new();
    for v in variants {
        let name = v.name.as_str();
        if name == "peb" || name == "peb-velocity-pi" {
            out.push(CellSpec {
                variant: v.clone(),
                environment: "free",
                delay_ms: 0.0,
                loss: DRIFT_LOSS.max(loss),
            });
        }
        if name == "model-mediated" || name == "wave" {
            for d in [200.0, 1000.0] {
                out.push(CellSpec {
                    variant: v.clone(),
                    environment: "compliant",
                    delay_ms: d,
                    loss,
                });
            }
        }
    }
    out
}

/// The whole result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Comparison {
    /// Every cell run (grid, then the extra cells the findings need).
    pub cells: Vec<Cell>,
    /// Per scheme variant: the delay (ms) at which it first lost stability
    /// in the search ([`SEARCH_RULE`]), or null.
    pub stability_delay_ms: BTreeMap<String, Option<f64>>,
    /// The search: environment, rule, and each variant's verdicts by delay.
    pub stability_search: Option<output::Search>,
    /// The verdict rule.
    pub verdict_rule: &'static str,
    /// 001's qualitative findings and whether this run reproduces each.
    pub findings: Vec<findings::Finding>,
    /// What the findings are checked on ([`findings::THREE_DOF_NOTE`]).
    pub findings_note: &'static str,
    /// Wall-clock time of the whole comparison (s).
    pub wall_seconds: f64,
}

/// Run the cells of `specs` on `threads` workers, printing progress to
/// stderr; `keep` whether to keep each trace.
///
/// # Errors
/// The first cell whose stations could not be built.
pub fn run_cells(
    base: &SimConfig,
    specs: &[CellSpec],
    threads: usize,
    duration: Option<f64>,
    keep: bool,
    label: &str,
) -> Result<Vec<(Cell, Option<Trace>)>> {
    let done = AtomicUsize::new(0);
    let n = specs.len();
    let results = par_map(specs, threads, |spec| {
        let started = Instant::now();
        let r = cell::run(base, spec, duration);
        let k = done.fetch_add(1, Ordering::Relaxed) + 1;
        match &r {
            Ok((c, _)) => eprintln!(
                "{label} [{k}/{n}] {} {} {} ms: {}{} ({:.1} s)",
                c.scheme,
                c.environment,
                c.delay_ms,
                c.verdict.name(),
                c.fault
                    .as_ref()
                    .map_or(String::new(), |f| format!(" ({f})")),
                started.elapsed().as_secs_f64()
            ),
            Err(e) => eprintln!("{label} [{k}/{n}] {e}"),
        }
        r.map(|(c, t)| (c, keep.then_some(t)))
    });
    results
        .into_iter()
        .collect::<Result<Vec<_>, String>>()
        .map_err(|e| anyhow::anyhow!(e))
}

/// The stability search ([`SEARCH_RULE`]) of the schemes called `names`
/// in `env`, on either system: the schemes in parallel on `threads`
/// workers, each up [`SEARCH_DELAYS_MS`] until the first delay whose
/// verdict is not bounded; `verdict_at(i, d)` is the verdict of scheme
/// `names[i]` at `d` ms each way and a note for the progress line (the
/// cell's numbers), which goes to stderr.
///
/// # Errors
/// The first cell that could not be run.
pub fn search(
    names: &[String],
    env: &str,
    threads: usize,
    verdict_at: impl Fn(usize, f64) -> Result<(verdict::Verdict, String), String> + Sync,
) -> Result<output::Search> {
    let done = AtomicUsize::new(0);
    let n = names.len();
    let index: Vec<usize> = (0..n).collect();
    let rows = par_map(
        &index,
        threads,
        |&i| -> Result<Vec<(f64, String)>, String> {
            let mut row = Vec::new();
            for &d in &SEARCH_DELAYS_MS {
                let started = Instant::now();
                let (verdict, note) = verdict_at(i, d)?;
                eprintln!(
                    "search {} {env} {d} ms: {} ({note}; {:.1} s)",
                    names[i],
                    verdict.name(),
                    started.elapsed().as_secs_f64()
                );
                row.push((d, verdict.name().to_string()));
                if verdict != verdict::Verdict::Bounded {
                    break;
                }
            }
            let k = done.fetch_add(1, Ordering::Relaxed) + 1;
            let last = match row.last() {
                Some((d, v)) if v != "bounded" => format!("first {v} at {d} ms"),
                _ => "bounded at every delay up to 1000 ms".to_string(),
            };
            eprintln!("search [{k}/{n}] {}: {last}", names[i]);
            Ok(row)
        },
    );
    let mut verdicts = BTreeMap::new();
    for (name, r) in names.iter().zip(rows) {
        verdicts.insert(name.clone(), r.map_err(|e| anyhow::anyhow!(e))?);
    }
    Ok(output::Search {
        environment: env.to_string(),
        rule: SEARCH_RULE,
        verdicts,
    })
}

/// The 3-DOF search's verdicts: a grid cell of `known` where it matches,
/// else the cell run.
fn search_3dof(
    base: &SimConfig,
    variants: &[Variant],
    env: &'static str,
    known: &[Cell],
    loss: f64,
    threads: usize,
    duration: Option<f64>,
) -> Result<output::Search> {
    let names: Vec<String> = variants.iter().map(|v| v.name.clone()).collect();
    search(&names, env, threads, |i, d| {
        let v = &variants[i];
        let found = known.iter().find(|c| {
            c.scheme == v.name && c.environment == env && c.delay_ms == d && c.loss == loss
        });
        let note = |c: &Cell| {
            format!(
                "true error rms {:.1} mm, peak contact {:.1} N",
                c.position_rmse_true * 1e3,
                c.peak_contact
            )
        };
        Ok(match found {
            Some(c) => (c.verdict, format!("grid cell: {}", note(c))),
            None => {
                let spec = CellSpec {
                    variant: v.clone(),
                    environment: env,
                    delay_ms: d,
                    loss,
                };
                let c = cell::run(base, &spec, duration)?.0;
                (c.verdict, note(&c))
            }
        })
    })
}

/// `teleop compare`.
///
/// # Errors
/// Bad options, a configuration that does not load, or an unwritable --out.
pub fn run(args: &CompareArgs) -> Result<()> {
    let started = Instant::now();
    let base = match &args.config {
        Some(p) => SimConfig::load(p)?,
        None => SimConfig::default(),
    };
    if let Some(s) = &args.system {
        let system: crate::config::System =
            s.parse().map_err(|e| anyhow::anyhow!("--system: {e}"))?;
        if system == crate::config::System::CrsA465 {
            let threads = args.threads.unwrap_or_else(|| {
                std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
            });
            let search = match args.search_environment.as_str() {
                _ if args.no_search => None,
                "free" => Some(Surface::Free),
                "compliant" => Some(Surface::BoxLid),
                "stiff" => Some(Surface::Table),
                other => bail!("--search-environment: unknown environment {other:?}: give one of free, compliant, stiff"),
            };
            return six::run(&base, threads, search, args.json);
        }
    }
    let names: Vec<String> = if args.schemes.is_empty() {
        cell::DEFAULT_VARIANTS
            .iter()
            .map(|s| s.to_string())
            .collect()
    } else {
        args.schemes.clone()
    };
    let variants = names
        .iter()
        .map(|n| Variant::parse(n.trim()))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| anyhow::anyhow!("--schemes: {e}"))?;
    let envs = args
        .environments
        .iter()
        .map(|e| cell::environment(e.trim()).map(|(n, _)| n))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| anyhow::anyhow!("--environments: {e}"))?;
    let (search_env, _) = cell::environment(&args.search_environment)
        .map_err(|e| anyhow::anyhow!("--search-environment: {e}"))?;
    for (i, &d) in args.delays.iter().enumerate() {
        if !(0.0..=1000.0).contains(&d) {
            bail!("--delays: {d} ms is outside 0 ..= 1000");
        }
        if args.delays[..i].contains(&d) {
            bail!("--delays: {d} ms is listed twice");
        }
    }
    for (i, e) in envs.iter().enumerate() {
        if envs[..i].contains(e) {
            bail!("--environments: {e} is listed twice");
        }
    }
    if !(0.0..=0.95).contains(&args.loss) {
        bail!("--loss: {} is outside 0 ..= 0.95", args.loss);
    }
    if let Some(d) = args.duration {
        if !(d >= 0.1 && d.is_finite()) {
            bail!("--duration: {d} s must be finite and at least 0.1 s (shorter is too short a run for a verdict)");
        }
    }
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("compare-out"));
    if args.plot || args.out.is_some() {
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut specs = Vec::new();
    for v in &variants {
        for &env in &envs {
            for &d in &args.delays {
                specs.push(CellSpec {
                    variant: v.clone(),
                    environment: env,
                    delay_ms: d,
                    loss: args.loss,
                });
            }
        }
    }
    for e in extra_specs(&variants, args.loss) {
        if !specs.contains(&e) {
            specs.push(e);
        }
    }
    let ran = run_cells(&base, &specs, threads, args.duration, args.plot, "cell")?;
    let cells: Vec<Cell> = ran.iter().map(|(c, _)| c.clone()).collect();
    if args.plot {
        for (c, t) in &ran {
            if let Some(t) = t {
                figures::write(c, t, &dir)?;
            }
        }
        eprintln!("figures in {}", dir.display());
    }
    let search = if args.no_search {
        None
    } else {
        Some(search_3dof(
            &base,
            &variants,
            search_env,
            &cells,
            args.loss,
            threads,
            args.duration,
        )?)
    };
    let stability_delay_ms = search
        .as_ref()
        .map(output::Search::first_unstable)
        .unwrap_or_default();
    let findings = findings::check(&cells, &stability_delay_ms);
    let result = Comparison {
        cells,
        stability_delay_ms,
        stability_search: search,
        verdict_rule: verdict::RULE,
        findings,
        findings_note: findings::THREE_DOF_NOTE,
        wall_seconds: started.elapsed().as_secs_f64(),
    };
    let json = serde_json::to_string_pretty(&result)?;
    if args.out.is_some() {
        let path = dir.join("compare.json");
        std::fs::write(&path, &json).with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        println!("{json}");
    } else {
        print!("{}", output::table(&result));
    }
    Ok(())
}
