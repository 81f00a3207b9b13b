//! The options of `teleop demo` and their checks, named by option.

use anyhow::{bail, Result};
use std::path::PathBuf;
use teleop::config::SimConfig;

#[derive(clap::Args)]
pub struct DemoArgs {
    /// The system: hydraulic-3dof (000, the default) or crs-a465 (001's CRS
    /// A465 with the twin pantograph, its crs-* scenarios of `teleop sim --list`).
    #[arg(long, default_value = "hydraulic-3dof")]
    system: String,
    /// Scenario the operator plays (default: ee-contact; crs-writing with --system crs-a465).
    #[arg(long)]
    scenario: Option<String>,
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
    /// Hardware of both daemons: `sim` in their processes, or `external`: two `teleop mock-driver` processes (HARDWARE.md).
    #[arg(long, value_enum, default_value = "sim")]
    backend: teleop::demo::Backend,
    /// Put a `teleop netem` between the daemons with this one-way delay each way (ms), 0 ..= 60000; with any of --delay-ms, --jitter-ms, --loss-pct, --burst the follower connects through it (the state datagrams too under `link.transport = "udp"`).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    delay_ms: f64,
    /// The netem's jitter, uniform in 0 ..= this (ms), 0 ..= 60000.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    jitter_ms: f64,
    /// The netem's mean loss each way (% of packets), 0 ..= 95.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    loss_pct: f64,
    /// The netem's mean loss burst (packets; 1 is independent loss, more is Gilbert-Elliott), 1 ..= 1e6.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    burst: f64,
}

pub fn run_demo(args: DemoArgs) -> Result<()> {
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
    let system: teleop::config::System = args
        .system
        .parse()
        .map_err(|e| anyhow::anyhow!("--system: {e}"))?;
    let impaired =
        args.delay_ms != 0.0 || args.jitter_ms != 0.0 || args.loss_pct != 0.0 || args.burst != 1.0;
    // listen, forward and udp are the demo's to set (`teleop::demo`)
    let netem = impaired.then(|| teleop::netem::NetemArgs {
        delay_ms: args.delay_ms,
        jitter_ms: args.jitter_ms,
        loss_pct: args.loss_pct,
        burst: args.burst,
        ..teleop::netem::NetemArgs::passthrough("", "")
    });
    if let Some(n) = &netem {
        // Each option in its own units, then the burst against the loss.
        n.params("forward")?;
    }
    if system == teleop::config::System::CrsA465 {
        if args.record.is_some() || args.backend != teleop::demo::Backend::Sim || netem.is_some() {
            bail!("--system crs-a465: --record, --backend external and the netem options (--delay-ms, --jitter-ms, --loss-pct, --burst) are for the 3-DOF system");
        }
        let name = args.scenario.as_deref().unwrap_or("crs-writing");
        let report = rt.block_on(teleop::demo_six::run(name, config))?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&report)?);
        } else {
            print!("{}", report.table());
        }
        if let Some(n) = report.signal {
            std::process::exit(128 + n);
        }
        return Ok(());
    }
    let scenario = args.scenario.unwrap_or_else(|| "ee-contact".into());
    // The command line's own values are checked here, so that an error
    // names the option, not a configuration key.
    let sc = teleop::demo::find_scenario(&scenario)?;
    if !(0.0..sc.duration).contains(&args.script_start) {
        bail!(
            "--script-start {} is outside the script of {} (0 ..< {:.0} s)",
            args.script_start,
            sc.name,
            sc.duration
        );
    }
    let opts = teleop::demo::DemoOptions {
        scenario,
        script_rate: args.script_rate,
        script_start: args.script_start,
        config,
        record: args.record,
        backend: args.backend,
        netem,
    };
    let report = match rt.block_on(teleop::demo::run(opts)) {
        Ok(r) => r,
        Err(e) => {
            // A script reading --json gets the cause on stdout too.
            if args.json {
                println!("{}", serde_json::json!({ "error": format!("{e:#}") }));
            }
            return Err(e);
        }
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.table());
    }
    if let Some(n) = report.signal {
        // Interrupted: the shell's convention, after the report.
        std::process::exit(128 + n);
    }
    Ok(())
}
