//! `follower`: the follower daemon. Reads the hydraulic arm's encoders and
//! chamber pressures, runs TSMCSPO toward the latest leader state at the
//! configured rate, streams the estimated reaction torque back, reconnects to
//! the leader after every loss, and offers the local operator endpoint
//! (`GET /status`, `POST /switch-on|/switch-off|/read|/stop`).

use anyhow::Result;
use clap::Parser;
use std::path::PathBuf;
use teleop_runtime::config::SimConfig;
use teleop_runtime::logging::{self, LogFormat};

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
    if let Some(a) = cli.connect {
        cfg.follower_daemon.connect = a;
    }
    if let Some(a) = cli.operator {
        cfg.follower_daemon.operator = a;
    }
    cfg.validate(&file)?;
    logging::init(cli.log_format);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(async {
        let running = teleop_runtime::daemon::start_follower(&cfg, &file).await?;
        running.wait().await;
        Ok(())
    })
}
