//! `teleop`: the bilateral teleoperation toolkit's command.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use teleop::config::{Scheduling, SimConfig};
use teleop::{identify, plot, scenario};

mod demo_cmd;
mod hw_cmd;
mod sim_cmd;
use sim_cmd::{run_sim, SimArgs};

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
    Demo(demo_cmd::DemoArgs),
    /// Run a scenario of 000 section 6 in lockstep simulated time and report tracking and force estimation.
    Sim(SimArgs),
    /// The scheme comparison of 001 chapter 5: every scheme × environment (free, compliant lid, stiff surface) × delay in simulated time, a stability delay search, and 001's findings checked.
    Compare(teleop::scheme_compare::CompareArgs),
    /// Fit the follower's gravity parameters by least squares from a slow sweep of the simulated plant through its sensors, and write them as a [nominal] file.
    Identify(IdentifyArgs),
    /// The reference hardware driver (HARDWARE.md): this project's simulated plant behind the `external` backend's socket.
    MockDriver(hw_cmd::MockDriverArgs),
    /// Record a side's encoder zero offsets from a pose the operator holds, and write its calibration file.
    Calibrate(hw_cmd::CalibrateArgs),
    /// Time the daemons' control loops and link against a bare-thread reference, back to back.
    Bench(BenchArgs),
    /// Forward kinematics, all eight inverse solutions and the Jacobian of the CRS A465 (001 chapter 2).
    Kinematics(teleop::kinematics::KinematicsArgs),
    /// The session parameters a side of a configuration sends in its handshake (their canonical encoding and digest) and the ranges it checks every state against: what a peer written from PROTOCOL.md must match.
    Params(teleop::params::ParamsArgs),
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
    /// Measure what recording costs: after the daemon phase, `--rounds` pairs of
    /// daemon phases without and with both daemons recording, in alternating order.
    #[arg(long)]
    record: bool,
    /// Pairs of phases for `--record`, 1 ..= 20 (the verdict is the median over them).
    #[arg(long, default_value_t = 3, requires = "record")]
    rounds: usize,
    /// `external`: also measure the external backend's exchange with `teleop mock-driver` processes against `sim`'s plant step, and the daemons on mock drivers.
    #[arg(long, value_enum, default_value = "sim")]
    backend: teleop::demo::Backend,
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
        Command::Compare(args) => teleop::scheme_compare::run(&args),
        Command::Identify(args) => run_identify(args),
        Command::Demo(args) => demo_cmd::run_demo(args),
        Command::Bench(args) => run_bench(args),
        Command::MockDriver(args) => hw_cmd::run_mock_driver(args),
        Command::Calibrate(args) => hw_cmd::run_calibrate(args),
        Command::Params(args) => {
            println!("{}", teleop::params::run(&args)?.trim_end());
            Ok(())
        }
        Command::Kinematics(args) => {
            let out = teleop::kinematics::run(&args)?;
            if out.ends_with('\n') {
                print!("{out}");
            } else {
                println!("{out}");
            }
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

fn run_bench(args: BenchArgs) -> Result<()> {
    if !(0.5..=3600.0).contains(&args.seconds) {
        bail!("--seconds {} is outside 0.5 ..= 3600", args.seconds);
    }
    if !(1..=20).contains(&args.rounds) {
        bail!("--rounds {} is outside 1 ..= 20", args.rounds);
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
        record_rounds: if args.record { args.rounds } else { 0 },
        external: args.backend == teleop::demo::Backend::External,
    };
    let report = teleop::bench::run(&rt, &opts)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.table());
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
        let contact: Vec<_> = scenario::all()
            .into_iter()
            .chain(scenario::comparison())
            .filter(|s| s.contact)
            .map(|s| s.name)
            .collect();
        bail!(
            "--scenario {}: the bias is measured before a contact; choose a contact scenario: {}",
            sc.name,
            contact.join(", ")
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
    let after = identify::identified_config(&cfg, &id);
    let bias = |c: &SimConfig| {
        identify::free_space_bias(c, &sc).map_err(|e| anyhow::anyhow!("{}: {e}", sc.name))
    };
    let (before_bias, after_bias) = (bias(&cfg)?, bias(&after)?);
    let text = identify::model_toml(&cfg, &id)?;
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
