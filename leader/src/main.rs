//! `leader`: the leader daemon. Reads the leader device's encoders, runs the
//! impedance controller at the configured rate, serves one follower over TCP
//! (a Noise IK channel, then the handshake of 000 §4.1 inside it), and offers the local
//! operator endpoint (`GET /status`, `POST /switch-on|/switch-off|/read|/stop`).

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use teleop_runtime::daemon::{self, Options, Which};
use teleop_runtime::logging::LogFormat;

#[derive(Parser)]
#[command(name = "leader", version, about = "teleop leader daemon (TCP server)")]
struct Cli {
    /// TOML configuration (see configs/leader.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Address to listen on for the follower (overrides leader_daemon.listen).
    #[arg(long)]
    listen: Option<String>,
    /// Local operator endpoint address (overrides leader_daemon.operator).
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
        link: cli.listen,
        operator: cli.operator,
        log_format: cli.log_format,
        show_default_config: cli.show_default_config,
        record: cli.record,
    };
    match daemon::main(Which::Leader, opts) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("leader: {}", daemon::report(e.as_ref()));
            ExitCode::FAILURE
        }
    }
}
