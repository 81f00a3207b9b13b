//! `teleop`: the bilateral teleoperation toolkit's command.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use teleop::config::SimConfig;
use teleop::{plot, scenario, sim};

#[derive(Parser)]
#[command(
    name = "teleop",
    version,
    about = "Bilateral teleoperation of a hydraulic arm: TSMCSPO follower, impedance leader, simulator"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario of 000 section 6 in lockstep simulated time and report tracking and force estimation.
    Sim(SimArgs),
}

#[derive(clap::Args)]
struct SimArgs {
    /// Scenario name (see --list).
    #[arg(long, required_unless_present_any = ["list", "show_default_config"])]
    scenario: Option<String>,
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
    /// List the scenarios and exit.
    #[arg(long)]
    list: bool,
    /// Print the default configuration as TOML and exit.
    #[arg(long)]
    show_default_config: bool,
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Sim(args) => run_sim(args),
    }
}

fn run_sim(args: SimArgs) -> Result<()> {
    if args.list {
        for s in scenario::all() {
            println!(
                "{:<11} experiments {:<4} {:>5.0} s  {}",
                s.name, s.experiments, s.duration, s.description
            );
        }
        return Ok(());
    }
    if args.show_default_config {
        print!("{}", toml::to_string(&SimConfig::default())?);
        return Ok(());
    }
    let name = args.scenario.as_deref().unwrap_or_default();
    let Some(sc) = scenario::find(name) else {
        let names: Vec<_> = scenario::all().iter().map(|s| s.name).collect();
        bail!(
            "unknown scenario {name:?}; choose one of {}",
            names.join(", ")
        );
    };
    let (cfg, file) = match &args.config {
        Some(p) => (SimConfig::load(p)?, p.display().to_string()),
        None => (SimConfig::default(), "<defaults>".to_string()),
    };
    let setup = sim::Setup::new(&cfg, &sc, &file)?;
    let record = args.out.is_some() || args.plot;
    let (report, series) = setup.run(&sc, record)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.table());
    }
    if let Some(series) = series {
        let dir = args.out.clone().unwrap_or_else(|| PathBuf::from("sim-out"));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        if args.out.is_some() {
            let path = dir.join(format!("{}.csv", sc.name));
            let file = std::fs::File::create(&path)
                .with_context(|| format!("creating {}", path.display()))?;
            let mut w = std::io::BufWriter::new(file);
            series
                .write_csv(&mut w)
                .with_context(|| format!("writing {}", path.display()))?;
            eprintln!("wrote {}", path.display());
        }
        if args.plot {
            for p in plot::write_figures(&series, sc.name, &dir)? {
                eprintln!("wrote {}", p.display());
            }
        }
    }
    Ok(())
}
