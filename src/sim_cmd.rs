//! `teleop sim`: its options, the single run with its CSV, plots and
//! recording, and the `--sweep`, `--merge` and `--tune-pd` studies.

use crate::find_scenario;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use teleop::config::{SimConfig, System};
use teleop::series::Series;
use teleop::{compare, plot, scenario, sim, sweep};

#[derive(clap::Args)]
pub struct SimArgs {
    /// Scenario name (see --list); with --sweep, only this scenario.
    #[arg(long, required_unless_present_any = ["list", "show_default_config", "sweep", "merge", "tune_pd"])]
    scenario: Option<String>,
    /// The system: hydraulic-3dof (000, the default) or crs-a465 (001's CRS
    /// A465 with the twin pantograph); sets `robot` and `device`. A crs-*
    /// scenario selects crs-a465 by itself.
    #[arg(long)]
    system: Option<String>,
    /// Follower tracking law: tsmcspo (000), or the baselines smcspo, pd (`follower.controller`).
    #[arg(long)]
    controller: Option<String>,
    /// Reaction-torque estimate: spo (eqs 45-48 of 000) or pressure (`follower.estimator`).
    #[arg(long)]
    estimator: Option<String>,
    /// Run the scenario under every controller × estimator and print them side by side.
    #[arg(long, conflicts_with_all = ["sweep", "out", "plot"])]
    compare: bool,
    /// Run every scenario over the grid of plant-vs-model errors (inertia, damping, bulk modulus, flow gain) and judge each cell.
    #[arg(long, conflicts_with_all = ["out", "plot"])]
    sweep: bool,
    /// With --sweep: only the corner points of the grid (quick look).
    #[arg(long, requires = "sweep")]
    corners: bool,
    /// With --sweep: run every N-th cell, starting with the K-th (1 <= K <= N), for batch schedulers.
    #[arg(long, value_name = "K/N", requires = "sweep")]
    shard: Option<String>,
    /// Join the --sweep --json outputs of shards into one table.
    #[arg(long, num_args = 1.., value_name = "FILES", conflicts_with_all = ["sweep", "compare"])]
    merge: Vec<PathBuf>,
    /// Search the PD baseline's bandwidth on the free-motion scenarios and print the trials.
    #[arg(long, conflicts_with_all = ["sweep", "compare", "merge"])]
    tune_pd: bool,
    /// Worker threads for --compare, --sweep and --tune-pd (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// TOML configuration; keys not given take the defaults of --show-default-config.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print the report as one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Write the time series as CSV (one row per control tick) into this directory.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write PNG figures (into --out, or ./sim-out).
    #[arg(long)]
    plot: bool,
    /// Record the run into this MCAP file (RECORDING.md; simulated clock).
    #[arg(long, value_name = "FILE.mcap", conflicts_with_all = ["sweep", "compare", "merge", "tune_pd"])]
    record: Option<PathBuf>,
    /// List the scenarios and exit.
    #[arg(long)]
    list: bool,
    /// Print the default configuration as TOML and exit.
    #[arg(long)]
    show_default_config: bool,
}

pub fn run_sim(args: SimArgs) -> Result<()> {
    if args.list {
        // The comparison's environments too (`teleop compare` sets their
        // wall; alone they meet `[environment]`'s).
        for s in scenario::all().into_iter().chain(scenario::comparison()) {
            println!(
                "{:<17} experiments {:<11} {:>5.0} s  {}",
                s.name, s.experiments, s.duration, s.description
            );
        }
        // 001's 6-DOF system (`--system crs-a465`).
        for s in teleop_runtime::cartesian::scenario::all() {
            println!(
                "{:<17} system crs-a465         {:>5.1} s  {}",
                s.name, s.duration, s.description
            );
        }
        return Ok(());
    }
    if args.show_default_config {
        print!("{}", toml::to_string(&SimConfig::default())?);
        return Ok(());
    }
    if !args.merge.is_empty() {
        return run_merge(&args);
    }
    let (mut cfg, file) = match &args.config {
        Some(p) => (SimConfig::load(p)?, p.display().to_string()),
        None => (SimConfig::default(), "<defaults>".to_string()),
    };
    if let Some(c) = &args.controller {
        cfg.follower.controller = c
            .parse()
            .map_err(|e| anyhow::anyhow!("--controller: {e}"))?;
    }
    if let Some(e) = &args.estimator {
        cfg.follower.estimator = e.parse().map_err(|e| anyhow::anyhow!("--estimator: {e}"))?;
    }
    if let Some(s) = &args.system {
        let system: System = s.parse().map_err(|e| anyhow::anyhow!("--system: {e}"))?;
        (cfg.robot, cfg.device) = system.keys();
    }
    let six = args
        .scenario
        .as_deref()
        .and_then(teleop_runtime::cartesian::scenario::find);
    if let Some(sc) = six {
        if args.system.is_some() && System::of_robot(cfg.robot) != System::CrsA465 {
            anyhow::bail!(
                "--scenario {}: a scenario of --system crs-a465, not of {}",
                sc.name,
                args.system.as_deref().unwrap_or_default()
            );
        }
        (cfg.robot, cfg.device) = System::CrsA465.keys();
        return run_six(&args, &cfg, &file, &sc);
    }
    if cfg.system(&file)? == System::CrsA465 {
        anyhow::bail!(
            "the crs-a465 system runs the crs-* scenarios (teleop sim --list), not {:?}",
            args.scenario.as_deref().unwrap_or("the 3-DOF studies")
        );
    }
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    if args.sweep {
        return run_sweep(&args, &cfg, threads);
    }
    if args.tune_pd {
        return run_tune_pd(&args, &cfg, threads);
    }
    let sc = find_scenario(args.scenario.as_deref().unwrap_or_default())?;
    if args.compare {
        let rows = compare::compare(&cfg, &sc, threads);
        if args.json {
            println!("{}", serde_json::to_string_pretty(&rows)?);
        } else {
            print!("{}", compare::table(&sc, &rows));
        }
        return Ok(());
    }
    let setup = sim::Setup::new(&cfg, &sc, &file)?;
    let record = args.out.is_some() || args.plot;
    let (dir, csv) = output_files(&args, sc.name)?;
    let result = match &args.record {
        Some(path) => teleop::simrecord::run(setup, &cfg, &sc, record, path),
        None => setup.run(&sc, record).map_err(anyhow::Error::from),
    };
    let (report, series) = match result {
        Ok(r) => r,
        Err(e) => {
            // What led up to a fault is what its user wants to see; a file
            // that cannot be written must not hide the fault itself.
            let series = e
                .downcast_ref::<sim::RunFault>()
                .and_then(|f| f.series.as_deref());
            if let Some(series) = series {
                if let Err(w) = write_series(series, csv, args.plot, sc.name, &dir) {
                    eprintln!("teleop: the series before the fault was not written: {w:#}");
                }
            }
            return Err(e);
        }
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.table());
    }
    if let Some(series) = series {
        write_series(&series, csv, args.plot, sc.name, &dir)?;
    }
    Ok(())
}

/// Write a run's time series as CSV (into `csv`, made before the run) and,
/// with `plot`, its figures into `dir`.
fn write_series(
    series: &Series,
    csv: Option<(PathBuf, std::fs::File)>,
    plot: bool,
    name: &str,
    dir: &Path,
) -> anyhow::Result<()> {
    if let Some((path, file)) = csv {
        let mut w = std::io::BufWriter::new(file);
        series
            .write_csv(&mut w)
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    if plot {
        for p in plot::write_figures(series, name, dir)? {
            eprintln!("wrote {}", p.display());
        }
    }
    Ok(())
}

/// The directory of `--out` / `--plot` (`./sim-out` for `--plot` alone)
/// and, with `--out`, the scenario's CSV file with its path. Both are made
/// before the run, so an unwritable `--out` fails at once, not after the
/// whole simulation.
///
/// # Errors
/// If the directory or the file cannot be created.
fn output_files(args: &SimArgs, name: &str) -> Result<(PathBuf, Option<(PathBuf, std::fs::File)>)> {
    let dir = args.out.clone().unwrap_or_else(|| PathBuf::from("sim-out"));
    if !(args.out.is_some() || args.plot) {
        return Ok((dir, None));
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let csv = match &args.out {
        Some(_) => {
            let path = dir.join(format!("{name}.csv"));
            let file = std::fs::File::create(&path)
                .with_context(|| format!("creating {}", path.display()))?;
            Some((path, file))
        }
        None => None,
    };
    Ok((dir, csv))
}

/// A scenario of the 6-DOF system: one lockstep run and its report.
fn run_six(
    args: &SimArgs,
    cfg: &SimConfig,
    file: &str,
    sc: &teleop_runtime::cartesian::scenario::CartesianScenario,
) -> Result<()> {
    if args.compare || args.sweep || args.tune_pd || args.record.is_some() {
        anyhow::bail!(
            "--scenario {}: --compare, --sweep, --tune-pd and --record are for the 3-DOF system; the 6-DOF run takes --out and --plot",
            sc.name
        );
    }
    if args.controller.is_some() || args.estimator.is_some() {
        anyhow::bail!(
            "--scenario {}: the 6-DOF slave runs TSMCSPO with the SPO's estimate; --controller and --estimator are for the 3-DOF follower",
            sc.name
        );
    }
    let setup = teleop::cartesian_sim::Setup::new(cfg, sc, file)?;
    let record = args.out.is_some() || args.plot;
    let (dir, csv) = output_files(args, sc.name)?;
    let ticks = (sc.duration / setup.period()).round() as usize + 1;
    let mut series =
        teleop::cartesian_sim::CartesianSeries::with_capacity(if record { ticks } else { 0 });
    let report = setup.run_with(sc, &mut |t, s| {
        if record {
            series.push(t, s);
        }
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.table());
    }
    // Written after a fault too: what led up to it is what its user wants;
    // a file that cannot be written must not hide the fault itself.
    let written = write_six_series(&series, csv, args.plot, sc.name, report.scheme, &dir);
    if let Some(f) = &report.fault {
        if let Err(w) = written {
            eprintln!("teleop: a file of the series before the fault was not written: {w:#}");
        }
        anyhow::bail!("{}: {f}", sc.name);
    }
    written?;
    Ok(())
}

/// Write a 6-DOF run's series as CSV (into `csv`, made before the run)
/// and, with `plot`, its figure into `dir`.
fn write_six_series(
    series: &teleop::cartesian_sim::CartesianSeries,
    csv: Option<(PathBuf, std::fs::File)>,
    plot: bool,
    name: &str,
    scheme: &str,
    dir: &Path,
) -> anyhow::Result<()> {
    // Each file is attempted even if the other failed.
    let csv = csv.map(|(path, file)| {
        let mut w = std::io::BufWriter::new(file);
        series
            .write_csv(&mut w)
            .and_then(|()| std::io::Write::flush(&mut w))
            .with_context(|| format!("writing {}", path.display()))
            .map(|()| eprintln!("wrote {}", path.display()))
    });
    let figure = (plot && !series.is_empty()).then(|| {
        series
            .write_figure(name, scheme, dir)
            .map(|p| eprintln!("wrote {}", p.display()))
    });
    csv.transpose()?;
    figure.transpose()?;
    Ok(())
}

fn run_sweep(args: &SimArgs, cfg: &SimConfig, threads: usize) -> Result<()> {
    let mut grid = if args.corners {
        sweep::Grid::corners()
    } else {
        sweep::Grid::standard()
    };
    if let Some(name) = &args.scenario {
        grid.scenarios = vec![find_scenario(name)?.name.to_string()];
    }
    let shard = match &args.shard {
        Some(s) => sweep::Shard::parse(s).map_err(anyhow::Error::msg)?,
        None => sweep::Shard::ALL,
    };
    eprintln!(
        "sweep: {} cells in the grid, shard {}/{}, {threads} worker thread(s)",
        grid.cells().len(),
        shard.part,
        shard.count
    );
    let out = sweep::run(cfg, &grid, shard, threads, &|line| eprintln!("{line}"));
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print!("{}", out.table());
    }
    Ok(())
}

fn run_merge(args: &SimArgs) -> Result<()> {
    let mut parts = Vec::new();
    for p in &args.merge {
        let text =
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        let part: sweep::SweepOutput = serde_json::from_str(&text).with_context(|| {
            format!(
                "{}: not the JSON of `teleop sim --sweep --json`",
                p.display()
            )
        })?;
        parts.push(part);
    }
    let all = sweep::merge(parts).map_err(anyhow::Error::msg)?;
    let missing = all.grid.cells().len() - all.cells.len();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&all)?);
    } else {
        print!("{}", all.table());
    }
    if missing > 0 {
        eprintln!("warning: {missing} cell(s) of the grid are in none of the files");
    }
    Ok(())
}

fn run_tune_pd(args: &SimArgs, cfg: &SimConfig, threads: usize) -> Result<()> {
    let (trials, best) = compare::tune_pd(cfg, threads);
    if args.json {
        let v = serde_json::json!({ "trials": trials, "best_bandwidth": best });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "PD search: K_p = J_n ω², K_d = 2ζ J_n ω (ζ = {}), ω on every joint; worst max|e| (deg) over the free-motion scenarios, inf if any scenario faulted",
        cfg.follower.pd.damping_ratio
    );
    println!(
        "{:>8} | {:>9} {:>9} {:>9} | fault",
        "ω rad/s", "base", "link2", "ee"
    );
    for t in &trials {
        let e = t.max_error_deg;
        println!(
            "{:>8} | {:>9.4} {:>9.4} {:>9.4} | {}",
            t.bandwidth,
            e[0],
            e[1],
            e[2],
            t.fault.as_deref().unwrap_or("-")
        );
    }
    println!(
        "best per joint: [follower.pd] bandwidth = [{}, {}, {}]",
        best[0], best[1], best[2]
    );
    Ok(())
}
