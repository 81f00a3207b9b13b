//! The whole of the `leader` and `follower` executables: options,
//! configuration, logging, runtime, run until stopped.

use super::{start_follower_with, start_leader_with, DaemonError, Hooks};
use crate::config::SimConfig;
use crate::realtime;
use crate::record::{self, Recorder, SessionInfo, Source};

/// Which daemon an executable is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    /// The `leader` executable.
    Leader,
    /// The `follower` executable.
    Follower,
}

/// Command-line options common to both executables.
#[derive(Debug, Clone)]
pub struct Options {
    /// TOML configuration file.
    pub config: Option<std::path::PathBuf>,
    /// Leader: listen address; follower: leader address.
    pub link: Option<String>,
    /// Operator endpoint address.
    pub operator: Option<String>,
    /// Log format.
    pub log_format: crate::logging::LogFormat,
    /// Print the default configuration and exit.
    pub show_default_config: bool,
    /// Record the run into this MCAP file (RECORDING.md).
    pub record: Option<std::path::PathBuf>,
}

/// The whole of a daemon executable: configuration, logging, runtime, run until stopped.
///
/// # Errors
/// Configuration, key, socket or runtime errors, for the caller to print.
pub fn main(which: Which, opts: Options) -> Result<(), Box<dyn std::error::Error>> {
    if opts.show_default_config {
        print!("{}", toml::to_string(&SimConfig::default())?);
        return Ok(());
    }
    let (mut cfg, file) = match &opts.config {
        Some(p) => (SimConfig::load(p)?, p.display().to_string()),
        None => (SimConfig::default(), "<defaults>".into()),
    };
    let (link, operator) = match which {
        Which::Leader => (
            &mut cfg.leader_daemon.listen,
            &mut cfg.leader_daemon.operator,
        ),
        Which::Follower => (
            &mut cfg.follower_daemon.connect,
            &mut cfg.follower_daemon.operator,
        ),
    };
    // A bad value given on the command line is blamed on its option, not
    // on the configuration key it overrides.
    let link_option = match which {
        Which::Leader => "--listen",
        Which::Follower => "--connect",
    };
    for (option, value, target) in [
        (link_option, opts.link, link),
        ("--operator", opts.operator, operator),
    ] {
        if let Some(a) = value {
            if !crate::config::is_host_port(&a) {
                return Err(DaemonError::BadOption { option, value: a }.into());
            }
            *target = a;
        }
    }
    cfg.validate(&file)?;
    crate::logging::init(opts.log_format);
    let rt = realtime::runtime(&cfg.realtime, 2)?;
    rt.block_on(async {
        // The file first: a bad path fails before anything runs.
        let out = match &opts.record {
            Some(p) => Some((p, Recorder::create(p)?, record::ring())),
            None => None,
        };
        let (out, hooks) = match out {
            Some((p, f, (tx, rx))) => (Some((p, f, rx)), Hooks { record: Some(tx) }),
            None => (None, Hooks::default()),
        };
        let (running, side) = match which {
            Which::Leader => (
                start_leader_with(&cfg, &file, hooks).await?,
                teleop_protocol::safety::Side::Leader,
            ),
            Which::Follower => (
                start_follower_with(&cfg, &file, hooks).await?,
                teleop_protocol::safety::Side::Follower,
            ),
        };
        let recorder = match out {
            Some((p, f, rx)) => {
                let source = Source {
                    side,
                    records: rx,
                    link: Some(running.link_stats.clone()),
                    session: SessionInfo::new(&cfg, side, "real", running.epoch_unix_ns),
                };
                running.operator.set_recording(p.display().to_string());
                Some(Recorder::start(f, p, vec![source])?)
            }
            None => None,
        };
        let ended = running.wait().await;
        if let Some(r) = recorder {
            r.finish()?;
        }
        if ended == crate::node::Ended::Died {
            return Err(DaemonError::ControlDied.into());
        }
        Ok::<(), Box<dyn std::error::Error>>(())
    })?;
    Ok(())
}
