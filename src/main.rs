//! `teleop`: the bilateral teleoperation toolkit's command.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use teleop::config::{Scheduling, SimConfig};
use teleop::{compare, identify, plot, scenario, sim, sweep};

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
    /// Leader and follower daemons on 127.0.0.1 over real sockets: handshake, operator procedure, ee-contact in real time, report.
    Demo(DemoArgs),
    /// Run a scenario of 000 section 6 in lockstep simulated time and report tracking and force estimation.
    Sim(SimArgs),
    /// Fit the follower's gravity parameters by least squares from a slow sweep of the simulated plant through its sensors, and write them as a [nominal] file.
    Identify(IdentifyArgs),
    /// Time the daemons' control loops and link against a bare-thread reference, back to back.
    Bench(BenchArgs),
    /// Forward kinematics, all eight inverse solutions and the Jacobian of the CRS A465 (001 chapter 2).
    Kinematics(teleop::kinematics::KinematicsArgs),
    /// A proxy that adds delay, jitter, loss (random or bursty), reordering, duplication and a bandwidth cap between two processes, over TCP or UDP.
    Netem(teleop::netem::NetemArgs),
    /// The report of `teleop sim` and the demo (tracking, contact, loop and link statistics) from one or two MCAP recordings.
    Report(ReportArgs),
    /// Write this host's link key pair for an identity (private key mode 0600, public key printed and in FILE.pub), or with --operator a bearer token for the operator endpoint.
    Keygen {
        /// Identity of the key pair: `leader` on the leader's host, the follower's `follower_daemon.identity` on a follower's.
        #[arg(
            long,
            conflicts_with = "operator",
            required_unless_present = "operator"
        )]
        identity: Option<String>,
        /// Write an operator endpoint token (for `leader_daemon.operator_token_file` / `follower_daemon.operator_token_file`) instead of a key pair.
        #[arg(long)]
        operator: bool,
        /// File to create (never overwritten); default `IDENTITY.key`. Required with --operator.
        file: Option<PathBuf>,
    },
}

#[derive(clap::Args)]
struct DemoArgs {
    /// Scenario the operator plays.
    #[arg(long, default_value = "ee-contact")]
    scenario: String,
    /// Play the script this many times faster than real time.
    #[arg(long, default_value_t = 2.0)]
    script_rate: f64,
    /// Script time to start from (s): by default the approach to the wall in
    /// ee-contact (82 s), so the contact, hold and pull-back take 29 s.
    #[arg(long, default_value_t = 82.0)]
    script_start: f64,
    /// TOML configuration for both sides (network addresses are replaced by loopback ones).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Print the daemons' logs.
    #[arg(long)]
    verbose: bool,
    /// Keep the demo's MCAP recording (both sides) in this file (RECORDING.md); the report is made from it either way.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
}

#[derive(clap::Args)]
struct ReportArgs {
    /// One recording with both sides (`teleop demo --record`, `teleop sim --record`), a leader's and a follower's of one session (aligned on the session clock), or two runs to compare side by side.
    #[arg(required = true, num_args = 1..=2, value_name = "FILE.mcap")]
    files: Vec<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Write the figures of `teleop sim --plot` into this directory.
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
}

/// Scheduling of `teleop bench` (`realtime.scheduling`).
#[derive(Clone, Copy, clap::ValueEnum)]
enum RealtimeArg {
    /// SCHED_FIFO (needs CAP_SYS_NICE or RLIMIT_RTPRIO; warned and measured without otherwise).
    Fifo,
    /// SCHED_OTHER, normal priority.
    Other,
}

#[derive(clap::Args)]
struct BenchArgs {
    /// Length of each phase, reference then daemons (s), 0.5 ..= 3600.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Scheduling of the daemons' and the reference's threads.
    #[arg(long, value_enum, default_value = "fifo")]
    realtime: RealtimeArg,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Run the daemon phase a second time with both daemons recording, and compare their lateness.
    #[arg(long)]
    record: bool,
}

#[derive(clap::Args)]
struct IdentifyArgs {
    /// TOML configuration: the plant to sweep and the [nominal] model to start from.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write the identified [nominal] section to this file (load it with `teleop sim --config FILE`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Contact scenario whose free-space τ̂_e bias is shown before and after.
    #[arg(long, default_value = "ee-contact")]
    scenario: String,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct SimArgs {
    /// Scenario name (see --list); with --sweep, only this scenario.
    #[arg(long, required_unless_present_any = ["list", "show_default_config", "sweep", "merge", "tune_pd"])]
    scenario: Option<String>,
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

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // Each cause once (anyhow's own printing repeats the causes that
            // our errors already name).
            eprintln!("teleop: {}", teleop_runtime::daemon::report(e.as_ref()));
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    match Cli::parse().command {
        Command::Sim(args) => run_sim(args),
        Command::Identify(args) => run_identify(args),
        Command::Demo(args) => run_demo(args),
        Command::Bench(args) => run_bench(args),
        Command::Kinematics(args) => {
            print!("{}", teleop::kinematics::run(&args)?);
            Ok(())
        }
        Command::Netem(args) => tokio::runtime::Runtime::new()?.block_on(teleop::netem::run(args)),
        Command::Report(args) => run_report(&args),
        Command::Keygen {
            identity: Some(identity),
            file,
            ..
        } => keygen(&identity, file),
        Command::Keygen { file, .. } => {
            let Some(file) = file else {
                bail!("--operator needs the FILE to write");
            };
            teleop_runtime::token::generate(&file)?;
            let f = file.display();
            eprintln!("wrote a new operator token to {f} (mode 0600); name it in leader_daemon.operator_token_file or follower_daemon.operator_token_file, and send it as `curl -H \"Authorization: Bearer $(cat {f})\" ...`");
            Ok(())
        }
    }
}

/// `teleop keygen --identity NAME [FILE]`: the key pair, and where its public key goes.
fn keygen(identity: &str, file: Option<PathBuf>) -> Result<()> {
    if !teleop_protocol::message::valid_identity(identity) {
        bail!(
            "--identity {identity:?} is refused: {} (it names the key pair in configurations and on the wire)",
            teleop_protocol::message::IDENTITY_RULE
        );
    }
    let file = file.unwrap_or_else(|| PathBuf::from(format!("{identity}.key")));
    let public = teleop_runtime::keyfile::generate(&file, identity)?;
    let pub_file = teleop_runtime::keyfile::public_path(&file);
    println!("{public}");
    eprintln!(
        "wrote the private key of {identity:?} to {} (mode 0600: it never leaves this host) and its public key to {}",
        file.display(),
        pub_file.display()
    );
    eprintln!(
        "on this host name the private key in the daemon's section: private_key_file = \"{}\"",
        file.display()
    );
    if identity == "leader" {
        eprintln!("on each follower's host pin the public key: [follower_daemon] leader_public_key = \"{public}\"");
    } else {
        eprintln!(
            "on the leader's host allow it: [leader_daemon.followers] {identity} = \"{public}\""
        );
    }
    Ok(())
}

fn run_demo(args: DemoArgs) -> Result<()> {
    if !(0.1..=20.0).contains(&args.script_rate) {
        bail!("--script-rate {} is outside 0.1 ..= 20", args.script_rate);
    }
    let config = match &args.config {
        Some(p) => SimConfig::load(p)?,
        None => SimConfig::default(),
    };
    if args.verbose {
        teleop_runtime::logging::init(teleop_runtime::logging::LogFormat::Text);
    }
    // The demo's network threads get the same real-time set-up as the daemons'.
    let rt = teleop_runtime::realtime::runtime(&config.realtime, 2)?;
    // The command line's own values are checked here, so that an error
    // names the option, not a configuration key.
    let sc = teleop::demo::find_scenario(&args.scenario)?;
    if !(0.0..sc.duration).contains(&args.script_start) {
        bail!(
            "--script-start {} is outside the script of {} (0 ..< {:.0} s)",
            args.script_start,
            sc.name,
            sc.duration
        );
    }
    let opts = teleop::demo::DemoOptions {
        scenario: args.scenario,
        script_rate: args.script_rate,
        script_start: args.script_start,
        config,
        record: args.record,
    };
    let report = rt.block_on(teleop::demo::run(opts))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.table());
    }
    Ok(())
}

fn run_bench(args: BenchArgs) -> Result<()> {
    if !(0.5..=3600.0).contains(&args.seconds) {
        bail!("--seconds {} is outside 0.5 ..= 3600", args.seconds);
    }
    let mut config = SimConfig::default();
    config.realtime.scheduling = match args.realtime {
        RealtimeArg::Fifo => Scheduling::Fifo,
        RealtimeArg::Other => Scheduling::Other,
    };
    let rt = teleop_runtime::realtime::runtime(&config.realtime, 2)?;
    let opts = teleop::bench::BenchOptions {
        seconds: args.seconds,
        config,
        record: args.record,
    };
    let report = teleop::bench::run(&rt, &opts)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.table());
    }
    Ok(())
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
    // The output directory and the CSV file are made before the run, so an
    // unwritable --out fails at once, not after the whole simulation.
    let dir = args.out.clone().unwrap_or_else(|| PathBuf::from("sim-out"));
    let csv = if record {
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        if args.out.is_some() {
            let path = dir.join(format!("{}.csv", sc.name));
            let file = std::fs::File::create(&path)
                .with_context(|| format!("creating {}", path.display()))?;
            Some((path, file))
        } else {
            None
        }
    } else {
        None
    };
    let (report, series) = match &args.record {
        Some(path) => teleop::simrecord::run(setup, &cfg, &sc, record, path)?,
        None => setup.run(&sc, record)?,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.table());
    }
    if let Some(series) = series {
        if let Some((path, file)) = csv {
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

fn run_identify(args: IdentifyArgs) -> Result<()> {
    let cfg = match &args.config {
        Some(p) => SimConfig::load(p)?,
        None => SimConfig::default(),
    };
    let sc = find_scenario(&args.scenario)?;
    if !sc.contact {
        bail!(
            "--scenario {}: the bias is measured before a contact; choose a contact scenario",
            sc.name
        );
    }
    // Open the output first: an unwritable path fails before the work.
    let out = match &args.out {
        Some(p) => Some((
            p,
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    let id = identify::identify(&cfg).map_err(|e| anyhow::anyhow!("identify: {e}"))?;
    let mut after = cfg.clone();
    after.nominal = id.model;
    let bias = |c: &SimConfig| {
        identify::free_space_bias(c, &sc).map_err(|e| anyhow::anyhow!("{}: {e}", sc.name))
    };
    let (before_bias, after_bias) = (bias(&cfg)?, bias(&after)?);
    let text = identify::nominal_toml(&id)?;
    if args.json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            identification: &'a identify::Identification,
            scenario: &'a str,
            before: identify::FreeSpaceBias,
            after: identify::FreeSpaceBias,
        }
        println!(
            "{}",
            serde_json::to_string_pretty(&Out {
                identification: &id,
                scenario: sc.name,
                before: before_bias,
                after: after_bias,
            })?
        );
    } else {
        println!("gravity products (kg·m), {} rows of the sweep:", id.rows);
        println!("             nominal   fitted    plant (truth, simulated)");
        for (name, n, f, p) in [
            (
                "P1 link 2",
                id.nominal.link2,
                id.fitted.link2,
                id.plant.link2,
            ),
            (
                "P2 end eff.",
                id.nominal.end_effector,
                id.fitted.end_effector,
                id.plant.end_effector,
            ),
        ] {
            println!("{name:<12} {n:>8.4} {f:>8.4} {p:>8.4}");
        }
        let a = |x: [f64; 2]| format!("{:.4e} / {:.4e}", x[0], x[1]);
        println!(
            "annulus area m² (link 2 / end effector): nominal {}, fitted {}, plant {}",
            a(id.nominal_annulus_area_m2),
            a(id.annulus_area_m2),
            a(id.plant_annulus_area_m2)
        );
        println!(
            "fitted Coulomb seal force {:.0} / {:.0} N; residual RMS {:.1} / {:.1} N·m (link 2 / end effector)",
            id.coulomb_n[0], id.coulomb_n[1], id.residual_rms_nm[0], id.residual_rms_nm[1]
        );
        println!(
            "\nfree-space τ̂_e in {} (1 s to first contact), mean (RMS) N·m; peak true contact torque N·m:",
            sc.name
        );
        println!("joint          before             after              contact peak");
        for (j, name) in scenario::JOINT_NAMES.iter().enumerate() {
            let peak = after_bias.contact_peak_nm[j];
            println!(
                "{name:<13} {:>7.1} ({:>6.1})  {:>7.1} ({:>6.1})  {:>8.1}  (after: mean {:.1} % of peak)",
                before_bias.mean_nm[j],
                before_bias.rms_nm[j],
                after_bias.mean_nm[j],
                after_bias.rms_nm[j],
                peak,
                100.0 * after_bias.mean_nm[j].abs() / peak.max(1e-9)
            );
        }
    }
    match out {
        Some((path, mut file)) => {
            use std::io::Write;
            file.write_all(text.as_bytes())
                .with_context(|| format!("writing {}", path.display()))?;
            eprintln!("wrote {}", path.display());
        }
        None if !args.json => print!("\n{text}"),
        None => {}
    }
    Ok(())
}

fn find_scenario(name: &str) -> Result<scenario::Scenario> {
    teleop::demo::find_scenario(name)
}

fn run_report(args: &ReportArgs) -> Result<()> {
    let recs = args
        .files
        .iter()
        .map(|f| teleop::recording::read(f))
        .collect::<Result<Vec<_>>>()?;
    for r in &recs {
        if let Some(why) = &r.truncated {
            eprintln!(
                "note: {} ends without its summary (the recorder was stopped hard); read up to its last complete chunk ({why})",
                r.file
            );
        }
    }
    let outcome = teleop::replay::report(&recs)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&outcome)?);
    } else {
        print!("{}", outcome.table());
    }
    if let Some(dir) = &args.plot {
        let runs: Vec<(&teleop::replay::Replay, String)> = match &outcome {
            teleop::replay::Outcome::Session(r) => vec![(&**r, String::new())],
            teleop::replay::Outcome::Compare(p) => {
                vec![(&p[0], "A-".to_string()), (&p[1], "B-".to_string())]
            }
        };
        for (r, prefix) in runs {
            let name = format!("{prefix}{}", r.report.scenario);
            for p in plot::write_figures(&r.series, &name, dir)? {
                eprintln!("wrote {}", p.display());
            }
        }
    }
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
