//! Starting and stopping a daemon: the control thread, the link task, the
//! operator endpoint and the logger, joined by preallocated wait-free
//! structures. Used by the `leader` and `follower` executables and by
//! `teleop demo`, which hosts both in one process.

use crate::assemble::joint_limits;
use crate::bridge::LinkAuth;
use crate::bridge::{Status, Truth};
use crate::config::{AuthConfig, ConfigError, SimConfig};
use crate::keyfile::{self, KeyFileError};
use crate::link::{self, NetPorts, SharedLinkStats};
use crate::node::{Node, Ports, Side, Timing};
use crate::operator::{self, Access, Operator};
use crate::realtime::{self, RealtimeError, RealtimeReport};
use crate::scenario;
use crate::sides::{FollowerSim, LeaderSim};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_protocol::auth::{Follower, Followers};
use teleop_protocol::keys::{PrivateKey, PublicKey};
use teleop_protocol::message::{AuthMode, Role};
use teleop_protocol::session::Config;
use teleop_protocol::validity::Limits;
use tokio::sync::watch;
use tracing::{info, warn};

/// Why a daemon could not start.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Bad key file.
    #[error(transparent)]
    Key(#[from] KeyFileError),
    /// Keyed authentication without this side's private key file.
    #[error("{file}: `{key}` is required with link.auth = \"keyed\": create a key pair on this host with `teleop keygen --identity {identity} {identity}.key` and name the file there")]
    NoKey {
        /// Configuration file.
        file: String,
        /// The missing key.
        key: &'static str,
        /// The identity to suggest.
        identity: String,
    },
    /// The follower has no pinned leader key.
    #[error("{file}: `follower_daemon.leader_public_key` is required with link.auth = \"keyed\": paste the public key that `teleop keygen --identity leader` printed on the leader's host (also in its .pub file)")]
    NoLeaderKey {
        /// Configuration file.
        file: String,
    },
    /// The leader allows no follower.
    #[error("{file}: no follower is allowed: add `[leader_daemon.followers]` with a line `NAME = \"x25519:…\"` per follower, its public key as `teleop keygen --identity NAME` printed it on the follower's host")]
    NoFollowers {
        /// Configuration file.
        file: String,
    },
    /// Puzzle-only mode on a non-loopback address without the explicit flag.
    #[error("{file}: link.auth = \"puzzle-only\" leaves the link unauthenticated and unencrypted, and {addr} (`{key}`) is not a loopback address; use auth = \"keyed\", or, on an isolated bench network only, also set link.allow_unauthenticated = true")]
    Unauthenticated {
        /// Configuration file.
        file: String,
        /// The configuration key of the address.
        key: &'static str,
        /// The address.
        addr: String,
    },
    /// The operator endpoint cannot be served as configured.
    #[error(transparent)]
    Endpoint(#[from] operator::EndpointError),
    /// A real-time step refused under `realtime.mode = "require"`.
    #[error(transparent)]
    Realtime(#[from] RealtimeError),
    /// The tokio runtime could not be built or set up.
    #[error(transparent)]
    Runtime(#[from] realtime::RuntimeError),
    /// Socket or thread error.
    #[error("{what}: {source}")]
    Io {
        /// What failed.
        what: String,
        /// Cause.
        source: std::io::Error,
    },
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> DaemonError {
    let what = what.into();
    move |source| DaemonError::Io { what, source }
}

/// A running daemon.
pub struct Running {
    /// The operator interface (also served over HTTP).
    pub operator: Arc<Operator>,
    /// Where the operator endpoint listens.
    pub operator_addr: SocketAddr,
    /// Leader: where it listens for the follower.
    pub link_addr: Option<SocketAddr>,
    /// Simulator ground truth, updated every tick.
    pub truth: triple_buffer::Output<Truth>,
    stop_tx: watch::Sender<bool>,
    control: Option<std::thread::JoinHandle<()>>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Running {
    /// Ask for a graceful stop.
    pub fn stop(&self) {
        self.stop_tx.send_replace(true);
    }

    /// Wait for a stop (operator `/stop`, [`Running::stop`], or Ctrl-C), then
    /// shut down: amplifiers off, shutdown notice to the partner, sockets closed.
    pub async fn wait(mut self) {
        let mut rx = self.stop_tx.subscribe();
        tokio::select! {
            _ = rx.wait_for(|s| *s) => {}
            _ = tokio::signal::ctrl_c() => { self.stop_tx.send_replace(true); }
        }
        if let Some(h) = self.control.take() {
            let _ = tokio::task::spawn_blocking(move || h.join()).await;
        }
        for t in self.tasks.drain(..) {
            let _ = tokio::time::timeout(Duration::from_secs(3), t).await;
        }
    }

    /// The latest status snapshot.
    pub fn status(&self) -> Status {
        self.operator.snapshot()
    }
}

fn is_loopback(addr: &str) -> bool {
    addr.parse::<SocketAddr>()
        .is_ok_and(|a| a.ip().is_loopback())
}

/// The link's keys and admission table from the configuration, with the
/// downgrade rules of puzzle-only mode; logs the mode at every start and
/// returns what `/status` shows of it.
fn link_security(
    cfg: &SimConfig,
    file: &str,
    role: Role,
) -> Result<(Option<PrivateKey>, Option<PublicKey>, Followers, LinkAuth), DaemonError> {
    let side = if role == Role::Leader {
        "leader"
    } else {
        "follower"
    };
    let (ld, fd) = (&cfg.leader_daemon, &cfg.follower_daemon);
    let names = |with_keys: bool| Followers {
        allowed: ld
            .followers
            .iter()
            .map(|(name, k)| Follower {
                name: name.clone(),
                key: if with_keys { PublicKey::parse(k) } else { None },
            })
            .collect(),
        revoked: ld
            .revoked_keys
            .iter()
            .filter_map(|k| PublicKey::parse(k))
            .collect(),
    };
    if role == Role::Leader && ld.followers.is_empty() {
        return Err(DaemonError::NoFollowers { file: file.into() });
    }
    if cfg.link.auth == AuthConfig::PuzzleOnly {
        let (key, addr) = match role {
            Role::Leader => ("leader_daemon.listen", &ld.listen),
            Role::Follower => ("follower_daemon.connect", &fd.connect),
        };
        if !is_loopback(addr) && !cfg.link.allow_unauthenticated {
            return Err(DaemonError::Unauthenticated {
                file: file.into(),
                key,
                addr: addr.clone(),
            });
        }
        let warning = "link.auth = \"puzzle-only\": the link is NOT authenticated and NOT encrypted; anyone who can reach it and knows the bit-reversal rule can connect, read and inject states";
        warn!(
            side,
            event = "auth",
            allow_unauthenticated = cfg.link.allow_unauthenticated,
            "{warning}"
        );
        let status = LinkAuth {
            mode: "puzzle-only",
            authenticated: false,
            public_key: None,
            warning: Some(warning.into()),
        };
        return Ok((None, None, names(false), status));
    }
    let (key_name, path, identity) = match role {
        Role::Leader => (
            "leader_daemon.private_key_file",
            &ld.private_key_file,
            "leader",
        ),
        Role::Follower => (
            "follower_daemon.private_key_file",
            &fd.private_key_file,
            fd.identity.as_str(),
        ),
    };
    let Some(path) = path else {
        return Err(DaemonError::NoKey {
            file: file.into(),
            key: key_name,
            identity: identity.into(),
        });
    };
    let key = keyfile::load(path)?;
    let pinned = match role {
        Role::Leader => None,
        Role::Follower => Some(
            fd.leader_public_key
                .as_deref()
                .and_then(PublicKey::parse)
                .ok_or_else(|| DaemonError::NoLeaderKey { file: file.into() })?,
        ),
    };
    info!(side, event = "auth", mode = "keyed", noise = teleop_protocol::noise::PARAMS, public_key = %key.public(), leader_key = ?pinned, "link: Noise channel, this host's public key {}", key.public());
    let status = LinkAuth {
        mode: "keyed",
        authenticated: true,
        public_key: Some(key.public().to_string()),
        warning: None,
    };
    Ok((Some(key), pinned, names(true), status))
}

fn protocol_config(
    cfg: &SimConfig,
    file: &str,
    role: Role,
) -> Result<(Config, LinkAuth), DaemonError> {
    let (static_key, leader_key, followers, status) = link_security(cfg, file, role)?;
    let jl = joint_limits(cfg, 0.0);
    let max_torque = cfg
        .follower
        .torque_limit
        .iter()
        .fold(0.0f64, |a, &b| a.max(b));
    let config = Config {
        role,
        auth: match cfg.link.auth {
            AuthConfig::Keyed => AuthMode::Keyed,
            AuthConfig::PuzzleOnly => AuthMode::PuzzleOnly,
        },
        static_key,
        leader_key,
        identity: cfg.follower_daemon.identity.clone(),
        followers,
        watchdog_us: (cfg.watchdog_ms() * 1e3) as u64,
        handshake_timeout_us: (cfg.link.handshake_timeout_ms * 1e3) as u64,
        max_rejected_streak: cfg.link.max_rejected_streak,
        max_invalid_streak: cfg.link.max_invalid_streak,
        limits: Limits {
            position_min: jl.position_min.into(),
            position_max: jl.position_max.into(),
            velocity_max: jl.velocity_max[0],
            operator_torque_max: 500.0,
            reaction_torque_max: 2.0 * max_torque,
            perturbation_max: 1e6,
        },
        parameters: session_parameters(cfg),
    };
    Ok((config, status))
}

/// What both sides must share, from the configuration (compared in the handshake).
pub fn session_parameters(cfg: &SimConfig) -> teleop_protocol::params::SessionParameters {
    let l = &cfg.leader;
    teleop_protocol::params::SessionParameters {
        period_us: (cfg.period() * 1e6).round() as u32,
        joints: 3,
        watchdog_ms: cfg.watchdog_ms().round() as u32,
        force_gain: l.force_gain,
        target_inertia: l.target_inertia,
        target_damping: l.target_damping,
        target_stiffness: l.target_stiffness,
    }
}

struct Rings<S: Side> {
    control: Ports<S>,
    net: NetPorts<S::Local, S::Remote>,
    commands: rtrb::Producer<crate::bridge::CommandRequest>,
    status: triple_buffer::Output<Status>,
    truth: triple_buffer::Output<Truth>,
    log: rtrb::Consumer<crate::bridge::LogEvent>,
}

fn rings<S: Side>() -> Result<Rings<S>, DaemonError> {
    let signals = Arc::new(crate::bridge::Signals::default());
    let (waker, wake_rx) = crate::node::Waker::pair().map_err(io("wake-up socket pair"))?;
    let (in_tx, in_rx) = rtrb::RingBuffer::new(4096);
    let (out_tx, out_rx) = rtrb::RingBuffer::new(4096);
    let (cmd_tx, cmd_rx) = rtrb::RingBuffer::new(64);
    let (log_tx, log_rx) = rtrb::RingBuffer::new(1024);
    let (status_in, status_out) = triple_buffer::triple_buffer(&Status::default());
    let (truth_in, truth_out) = triple_buffer::triple_buffer(&Truth::default());
    Ok(Rings {
        control: Ports {
            inbound: in_rx,
            commands: cmd_rx,
            outbound: out_tx,
            signals: signals.clone(),
            wake: Some(waker),
            log: log_tx,
            status: status_in,
            truth: Some(truth_in),
        },
        net: NetPorts {
            inbound: in_tx,
            outbound: out_rx,
            signals,
            wake: wake_rx,
        },
        commands: cmd_tx,
        status: status_out,
        truth: truth_out,
        log: log_rx,
    })
}

/// Start the control thread: it applies `[realtime]` to itself (reported
/// back before the loop starts) and then runs the node. Refused under
/// `"require"`, the thread ends without running and the error is returned.
fn spawn_control<S: Side>(
    name: &str,
    side: S,
    ports: Ports<S>,
    cfg: &SimConfig,
    epoch: Instant,
    stop: Arc<AtomicBool>,
) -> Result<(std::thread::JoinHandle<()>, RealtimeReport), DaemonError> {
    let timing = Timing {
        period: Duration::from_secs_f64(cfg.period()),
        miss_threshold: Duration::from_secs_f64(cfg.realtime.miss_threshold_ms * 1e-3),
        max_miss_streak: cfg.realtime.max_miss_streak,
        max_stall: Duration::from_secs_f64(cfg.max_stall_ms() * 1e-3),
        remote_timeout: Duration::from_secs_f64(cfg.watchdog_ms() * 1e-3),
    };
    let node = Node::new(side, ports, timing, epoch);
    let rt = cfg.realtime.clone();
    let thread = format!("{name}-control");
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    let handle = std::thread::Builder::new()
        .name(thread.clone())
        .spawn(move || {
            let applied = realtime::apply(&rt, &thread);
            let go = applied.is_ok();
            // Nobody waiting for the verdict means the start was abandoned:
            // never run a loop nobody supervises.
            if tx.send(applied).is_ok() && go {
                node.run(stop);
            }
        })
        .map_err(io("starting the control thread"))?;
    let applied = match rx.recv() {
        Ok(Ok(a)) => a,
        Ok(Err(e)) => {
            let _ = handle.join();
            return Err(e.into());
        }
        Err(_) => {
            let _ = handle.join();
            return Err(DaemonError::Io {
                what: "starting the control thread".into(),
                source: std::io::Error::other("it ended before its real-time set-up"),
            });
        }
    };
    realtime::log(
        &applied,
        cfg.realtime.wants_fifo() && cfg.link.watchdog_ms.is_none(),
    );
    let network = realtime::network().and_then(|r| r.as_ref().ok()).cloned();
    Ok((
        handle,
        RealtimeReport {
            control: applied,
            network,
        },
    ))
}

struct Common {
    operator: Arc<Operator>,
    operator_addr: SocketAddr,
    stop_tx: watch::Sender<bool>,
    stop_flag: Arc<AtomicBool>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

async fn common(
    side_name: &'static str,
    operator_addr: &str,
    access: Access,
    commands: rtrb::Producer<crate::bridge::CommandRequest>,
    status: triple_buffer::Output<Status>,
    log: rtrb::Consumer<crate::bridge::LogEvent>,
    stats: SharedLinkStats,
) -> Result<Common, DaemonError> {
    let protection = if access.protected() {
        "bearer token"
    } else {
        "none (loopback)"
    };
    let (stop_tx, mut stop_rx) = watch::channel(false);
    let stop_flag = Arc::new(AtomicBool::new(false));
    let operator = Arc::new(Operator::new(
        side_name,
        commands,
        status,
        stats,
        stop_tx.clone(),
    ));
    let listener = tokio::net::TcpListener::bind(operator_addr)
        .await
        .map_err(io(format!("operator endpoint {operator_addr}")))?;
    let addr = listener.local_addr().map_err(io("operator endpoint"))?;
    let app = operator::router(operator.clone(), access)
        .into_make_service_with_connect_info::<SocketAddr>();
    let mut shut = stop_tx.subscribe();
    let mut tasks = vec![tokio::spawn(async move {
        let _ = axum::serve(listener, app)
            .with_graceful_shutdown(async move {
                let _ = shut.wait_for(|s| *s).await;
            })
            .await;
    })];
    let flag = stop_flag.clone();
    tasks.push(tokio::spawn(async move {
        let _ = stop_rx.wait_for(|s| *s).await;
        flag.store(true, Ordering::Relaxed);
    }));
    tasks.push(tokio::spawn(crate::logging::run(side_name, log)));
    info!(side = side_name, event = "start", operator = %addr, operator_auth = protection, "operator endpoint listening (authentication: {protection}); amplifiers off");
    Ok(Common {
        operator,
        operator_addr: addr,
        stop_tx,
        stop_flag,
        tasks,
    })
}

/// Start the leader daemon. `file` names the configuration in messages.
///
/// # Errors
/// [`DaemonError`] for bad configuration, keys or sockets.
pub async fn start_leader(cfg: &SimConfig, file: &str) -> Result<Running, DaemonError> {
    let epoch = Instant::now();
    let sc = scenario::find(&cfg.leader_daemon.scenario).ok_or_else(|| ConfigError::Invalid {
        file: file.into(),
        key: "leader_daemon.scenario".into(),
        message: "unknown".into(),
    })?;
    let side = LeaderSim::new(cfg, &sc, file)?;
    let (pcfg, link_auth) = protocol_config(cfg, file, Role::Leader)?;
    let r = rings::<LeaderSim>()?;
    let stats = SharedLinkStats::default();
    // The link listens before the operator endpoint answers: whoever takes
    // a `/status` reply as "started" can connect at once.
    let listener = tokio::net::TcpListener::bind(&cfg.leader_daemon.listen)
        .await
        .map_err(io(format!("listening on {}", cfg.leader_daemon.listen)))?;
    let link_addr = listener.local_addr().map_err(io("listener"))?;
    info!(side = "leader", event = "start", listen = %link_addr, "waiting for the follower");
    let ld = &cfg.leader_daemon;
    let access = Access::configure(
        "leader",
        file,
        &ld.operator,
        ld.operator_token_file.as_deref(),
    )?;
    let mut c = common(
        "leader",
        &ld.operator,
        access,
        r.commands,
        r.status,
        r.log,
        stats.clone(),
    )
    .await?;
    c.operator.set_link_auth(link_auth);
    let (control, rt) = spawn_control("leader", side, r.control, cfg, epoch, c.stop_flag.clone())?;
    c.operator.set_realtime(rt);
    c.tasks.push(tokio::spawn(link::serve(
        listener,
        pcfg,
        r.net,
        stats,
        epoch,
        link::Handshakes {
            max_pending: cfg.leader_daemon.max_pending_handshakes as usize,
        },
        c.stop_tx.subscribe(),
    )));
    Ok(Running {
        operator: c.operator,
        operator_addr: c.operator_addr,
        link_addr: Some(link_addr),
        truth: r.truth,
        stop_tx: c.stop_tx,
        control: Some(control),
        tasks: c.tasks,
    })
}

/// Start the follower daemon; it connects to `cfg.follower_daemon.connect` and
/// reconnects after every loss.
///
/// # Errors
/// [`DaemonError`] for bad configuration, keys or sockets.
pub async fn start_follower(cfg: &SimConfig, file: &str) -> Result<Running, DaemonError> {
    let epoch = Instant::now();
    let fd = &cfg.follower_daemon;
    let sc = scenario::find(&fd.scenario).ok_or_else(|| ConfigError::Invalid {
        file: file.into(),
        key: "follower_daemon.scenario".into(),
        message: "unknown".into(),
    })?;
    let side = FollowerSim::new(cfg, &sc, file)?;
    let (pcfg, link_auth) = protocol_config(cfg, file, Role::Follower)?;
    let r = rings::<FollowerSim>()?;
    let stats = SharedLinkStats::default();
    let access = Access::configure(
        "follower",
        file,
        &fd.operator,
        fd.operator_token_file.as_deref(),
    )?;
    let mut c = common(
        "follower",
        &fd.operator,
        access,
        r.commands,
        r.status,
        r.log,
        stats.clone(),
    )
    .await?;
    c.operator.set_link_auth(link_auth);
    let (control, rt) =
        spawn_control("follower", side, r.control, cfg, epoch, c.stop_flag.clone())?;
    c.operator.set_realtime(rt);
    let backoff = (
        Duration::from_secs_f64(fd.reconnect_min_ms * 1e-3),
        Duration::from_secs_f64(fd.reconnect_max_ms * 1e-3),
    );
    c.tasks.push(tokio::spawn(link::connect(
        fd.connect.clone(),
        pcfg,
        r.net,
        stats,
        epoch,
        backoff,
        c.stop_tx.subscribe(),
    )));
    Ok(Running {
        operator: c.operator,
        operator_addr: c.operator_addr,
        link_addr: None,
        truth: r.truth,
        stop_tx: c.stop_tx,
        control: Some(control),
        tasks: c.tasks,
    })
}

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
    if let Some(a) = opts.link {
        *link = a;
    }
    if let Some(a) = opts.operator {
        *operator = a;
    }
    cfg.validate(&file)?;
    crate::logging::init(opts.log_format);
    let rt = realtime::runtime(&cfg.realtime, 2)?;
    rt.block_on(async {
        let running = match which {
            Which::Leader => start_leader(&cfg, &file).await?,
            Which::Follower => start_follower(&cfg, &file).await?,
        };
        running.wait().await;
        Ok::<(), DaemonError>(())
    })?;
    Ok(())
}
