//! Starting each daemon: its system's side, the protocol configuration and
//! keys, the parts ([`super::parts`]) and its own link task (the leader
//! listens, the follower connects and reconnects).

use super::error::io;
use super::parts::Parts;
use super::security::protocol_config;
use super::{DaemonError, Hooks, Running};
use crate::config::{ConfigError, SimConfig, System};
use crate::link::{self, WireState};
use crate::node::Side;
use crate::operator::Access;
use crate::scenario;
use crate::sides::cartesian::{CartesianFollowerSim, CartesianLeaderSim};
use crate::sides::{FollowerSim, LeaderSim};
use std::time::Duration;
use teleop_protocol::message::Role;
use tracing::info;

/// Start the leader daemon. `file` names the configuration in messages.
///
/// # Errors
/// [`DaemonError`] for bad configuration, keys or sockets.
pub async fn start_leader(cfg: &SimConfig, file: &str) -> Result<Running, DaemonError> {
    start_leader_with(cfg, file, Hooks::default()).await
}

/// [`start_leader`] with [`Hooks`].
///
/// # Errors
/// [`DaemonError`] for bad configuration, keys or sockets.
pub async fn start_leader_with(
    cfg: &SimConfig,
    file: &str,
    hooks: Hooks,
) -> Result<Running, DaemonError> {
    match System::of_device(cfg.device) {
        System::Hydraulic3dof => {
            let sc =
                hydraulic_scenario(&cfg.leader_daemon.scenario, "leader_daemon.scenario", file)?;
            let side = LeaderSim::new(cfg, &sc, file)?;
            leader_side(cfg, file, hooks, side).await
        }
        System::CrsA465 => {
            let side = CartesianLeaderSim::new(cfg, file)?;
            leader_side(cfg, file, hooks, side).await
        }
    }
}

/// The 3-DOF scenario `name` (config key `key` of `file`).
///
/// # Errors
/// [`ConfigError::Invalid`] naming the key and the scenarios there are.
fn hydraulic_scenario(
    name: &str,
    key: &str,
    file: &str,
) -> Result<scenario::Scenario, ConfigError> {
    scenario::find(name).ok_or_else(|| {
        let names: Vec<_> = scenario::all().iter().map(|s| s.name).collect();
        ConfigError::Invalid {
            file: file.into(),
            key: key.into(),
            message: format!(
                "unknown scenario {name:?}; choose one of {}",
                names.join(", ")
            ),
        }
    })
}

/// The leader daemon around `side` (its system's stations and state frames).
async fn leader_side<S: Side>(
    cfg: &SimConfig,
    file: &str,
    hooks: Hooks,
    side: S,
) -> Result<Running, DaemonError>
where
    S::Local: WireState,
    S::Remote: WireState,
{
    let parts = Parts::<S>::new(hooks)?;
    let (pcfg, link_auth) = protocol_config(cfg, file, Role::Leader)?;
    // The link listens before the operator endpoint answers: whoever takes
    // a `/status` reply as "started" can connect at once.
    let listener = tokio::net::TcpListener::bind(&cfg.leader_daemon.listen)
        .await
        .map_err(io(format!("listening on {}", cfg.leader_daemon.listen)))?;
    let link_addr = listener.local_addr().map_err(io("listener"))?;
    // `link.transport = "udp"`: the state datagrams on the same port.
    let udp = (cfg.link.transport == crate::config::TransportConfig::Udp)
        .then(|| link::bind_datagrams(link_addr))
        .transpose()
        .map_err(io(format!(
            "binding UDP {link_addr} (link.transport = \"udp\")"
        )))?;
    info!(side = "leader", event = "start", listen = %link_addr, "waiting for the follower");
    let ld = &cfg.leader_daemon;
    let access = Access::configure(
        "leader",
        file,
        &ld.operator,
        ld.operator_token_file.as_deref(),
    )?;
    let (epoch, stats) = (parts.epoch, parts.stats.clone());
    let (mut running, net) = parts
        .start("leader", cfg, (&ld.operator, access), link_auth, side)
        .await?;
    running.link_addr = Some(link_addr);
    running.tasks.push(tokio::spawn(link::serve(
        listener,
        udp,
        pcfg,
        net,
        stats,
        epoch,
        link::Handshakes {
            max_pending: ld.max_pending_handshakes as usize,
            max_pending_per_source: ld.max_pending_per_source as usize,
            rate_per_s: ld.handshake_rate_per_source,
            burst: ld.handshake_burst_per_source,
        },
        running.stop_tx.subscribe(),
    )));
    Ok(running)
}

/// Start the follower daemon; it connects to `cfg.follower_daemon.connect` and
/// reconnects after every loss.
///
/// # Errors
/// [`DaemonError`] for bad configuration, keys or sockets.
pub async fn start_follower(cfg: &SimConfig, file: &str) -> Result<Running, DaemonError> {
    start_follower_with(cfg, file, Hooks::default()).await
}

/// [`start_follower`] with [`Hooks`].
///
/// # Errors
/// [`DaemonError`] for bad configuration, keys or sockets.
pub async fn start_follower_with(
    cfg: &SimConfig,
    file: &str,
    hooks: Hooks,
) -> Result<Running, DaemonError> {
    match System::of_robot(cfg.robot) {
        System::Hydraulic3dof => {
            let sc = hydraulic_scenario(
                &cfg.follower_daemon.scenario,
                "follower_daemon.scenario",
                file,
            )?;
            let side = FollowerSim::new(cfg, &sc, file)?;
            follower_side(cfg, file, hooks, side).await
        }
        System::CrsA465 => {
            let side = CartesianFollowerSim::new(cfg, file)?;
            follower_side(cfg, file, hooks, side).await
        }
    }
}

/// The follower daemon around `side` (its system's stations and state frames).
async fn follower_side<S: Side>(
    cfg: &SimConfig,
    file: &str,
    hooks: Hooks,
    side: S,
) -> Result<Running, DaemonError>
where
    S::Local: WireState,
    S::Remote: WireState,
{
    let parts = Parts::<S>::new(hooks)?;
    let fd = &cfg.follower_daemon;
    let (pcfg, link_auth) = protocol_config(cfg, file, Role::Follower)?;
    let access = Access::configure(
        "follower",
        file,
        &fd.operator,
        fd.operator_token_file.as_deref(),
    )?;
    let (epoch, stats) = (parts.epoch, parts.stats.clone());
    let (mut running, net) = parts
        .start("follower", cfg, (&fd.operator, access), link_auth, side)
        .await?;
    let backoff = (
        Duration::from_secs_f64(fd.reconnect_min_ms * 1e-3),
        Duration::from_secs_f64(fd.reconnect_max_ms * 1e-3),
    );
    let stop = running.stop_tx.clone();
    running.tasks.push(tokio::spawn(link::connect(
        fd.connect.clone(),
        pcfg,
        net,
        stats,
        epoch,
        backoff,
        link::OnPartnerStop {
            mode: fd.on_leader_stop,
            stop,
        },
    )));
    Ok(running)
}
