//! `leader`: the leader daemon. Reads the leader device's encoders, runs the
//! impedance controller at the configured rate, serves one follower over TCP
//! (handshake of 000 §4.1 plus keyed authentication), and offers the local
//! operator endpoint (`GET /status`, `POST /switch-on|/switch-off|/read|/stop`).

use anyhow::Result;
use clap::Parser;
use std::path::PathBuf;
use teleop_runtime::config::SimConfig;
use teleop_runtime::logging::{self, LogFormat};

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
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    if cli.show_default_config {
        print!("{}", toml::to_string(&SimConfig::default())?);
        return Ok(());
    }
    let (mut cfg, file) = match &cli.config {
        Some(p) => (SimConfig::load(p)?, p.display().to_string()),
        None => (SimConfig::default(), "<defaults>".into()),
    };
    if let Some(a) = cli.listen {
        cfg.leader_daemon.listen = a;
    }
    if let Some(a) = cli.operator {
        cfg.leader_daemon.operator = a;
    }
    cfg.validate(&file)?;
    logging::init(cli.log_format);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(async {
        let running = teleop_runtime::daemon::start_leader(&cfg, &file).await?;
        running.wait().await;
        Ok(())
    })
}
