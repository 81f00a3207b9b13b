//! `follower`: the follower daemon. Reads the hydraulic arm's encoders and
//! chamber pressures, runs TSMCSPO toward the latest leader state at the
//! configured rate, streams the estimated reaction torque back, reconnects to
//! the leader after every loss, and offers the local operator endpoint
//! (`GET /status`, `POST /switch-on|/switch-off|/read|/stop`).

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use teleop_runtime::daemon::{self, Options, Which};
use teleop_runtime::logging::LogFormat;

#[derive(Parser)]
#[command(
    name = "follower",
    version,
    about = "teleop follower daemon (TCP client)"
)]
struct Cli {
    /// TOML configuration (see configs/follower.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Leader address to connect to (overrides follower_daemon.connect).
    #[arg(long)]
    connect: Option<String>,
    /// Local operator endpoint address (overrides follower_daemon.operator).
    #[arg(long)]
    operator: Option<String>,
    /// Log format.
    #[arg(long, value_enum, default_value = "text")]
    log_format: LogFormat,
    /// Print the default configuration and exit.
    #[arg(long)]
    show_default_config: bool,
    /// Record the run into this MCAP file (channels in RECORDING.md).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let opts = Options {
        config: cli.config,
        link: cli.connect,
        operator: cli.operator,
        log_format: cli.log_format,
        show_default_config: cli.show_default_config,
        record: cli.record,
    };
    match daemon::main(Which::Follower, opts) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("follower: {}", daemon::report(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}
