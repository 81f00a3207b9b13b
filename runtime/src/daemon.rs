//! Starting and stopping a daemon: the control thread, the link task, the
//! operator endpoint and the logger, joined by preallocated wait-free
//! structures. Used by the `leader` and `follower` executables and by
//! `teleop demo`, which hosts both in one process.

mod cli;
mod error;
mod security;

pub use cli::{main, Options, Which};
use error::io;
pub use error::{report, DaemonError};
use security::protocol_config;
pub use security::{session_parameters, state_limits};

use crate::bridge::{Status, Truth};
use crate::config::{ConfigError, SimConfig, System};
use crate::link::{self, NetPorts, SharedLinkStats, WireState};
use crate::node::{Ended, Node, Ports, Side, Timing};
use crate::operator::{self, Access, Operator};
use crate::realtime::{self, RealtimeReport};
use crate::scenario;
use crate::sides::cartesian::{CartesianFollowerSim, CartesianLeaderSim};
use crate::sides::{FollowerSim, LeaderSim};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_protocol::message::Role;
use tokio::sync::watch;
use tracing::{info, warn};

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
    side: &'static str,
    /// The link's statistics (the recording samples them).
    pub link_stats: SharedLinkStats,
    /// Control-clock time 0 as Unix time (ns), the recording's `log_time` base.
    pub epoch_unix_ns: u64,
    stop_tx: watch::Sender<bool>,
    control: Option<std::thread::JoinHandle<Ended>>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Running {
    /// Ask for a graceful stop.
    pub fn stop(&self) {
        self.stop_tx.send_replace(true);
    }

    /// Wait for a stop (operator `/stop`, [`Running::stop`], Ctrl-C or
    /// SIGTERM, or the leader's stop under `follower_daemon.on_leader_stop =
    /// "exit"`), then shut down: amplifiers off, shutdown notice to the
    /// partner, sockets closed; logs the stop and its end. A control
    /// thread that died ([`Ended::Died`]) stops the daemon too, and is
    /// returned so the executable exits with an error (a service manager
    /// then restarts it).
    pub async fn wait(mut self) -> Ended {
        let mut rx = self.stop_tx.subscribe();
        let side = self.side;
        // A service manager stops with SIGTERM: the same graceful stop as Ctrl-C.
        let term = async {
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(mut s) => {
                    s.recv().await;
                }
                Err(e) => {
                    warn!(side, event = "stop", error = %e, "SIGTERM not handled");
                    std::future::pending::<()>().await;
                }
            }
        };
        let why = tokio::select! {
            _ = rx.wait_for(|s| *s) => "a stop request (operator /stop, the leader's stop with on_leader_stop = \"exit\", or the control thread's death)",
            _ = tokio::signal::ctrl_c() => "Ctrl-C (SIGINT)",
            () = term => "SIGTERM",
        };
        self.stop_tx.send_replace(true);
        info!(
            side,
            event = "stop",
            "{side} stopping on {why}: amplifiers off, shutdown notice to the partner"
        );
        let mut ended = Ended::Stopped;
        if let Some(h) = self.control.take() {
            ended = match tokio::task::spawn_blocking(move || h.join()).await {
                Ok(Ok(e)) => e,
                _ => Ended::Died,
            };
        }
        for t in self.tasks.drain(..) {
            let _ = tokio::time::timeout(Duration::from_secs(3), t).await;
        }
        info!(side, event = "stop", "{side} stopped");
        ended
    }

    /// The latest status snapshot.
    pub fn status(&self) -> Status {
        self.operator.snapshot()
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

/// What a caller adds to a daemon beyond its configuration.
#[derive(Default)]
pub struct Hooks {
    /// Where the control thread sends its recording ([`crate::record`]).
    pub record: Option<rtrb::Producer<crate::record::Record>>,
}

fn epoch_unix_ns(epoch: Instant) -> u64 {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    now.saturating_sub(epoch.elapsed()).as_nanos() as u64
}

fn rings<S: Side>(hooks: Hooks) -> Result<Rings<S>, DaemonError> {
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
            record: hooks.record,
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
    stop_daemon: watch::Sender<bool>,
) -> Result<(std::thread::JoinHandle<Ended>, RealtimeReport), DaemonError> {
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
            if !(tx.send(applied).is_ok() && go) {
                return Ended::Stopped;
            }
            let ended = node.run(stop);
            if ended == Ended::Died {
                tracing::error!(
                    event = "control",
                    thread = %thread,
                    "the control thread panicked outside its tick's guard and ended: safe command written, the partner told to shut down; the daemon stops"
                );
                stop_daemon.send_replace(true);
            }
            ended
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
    let epoch = Instant::now();
    let (pcfg, link_auth) = protocol_config(cfg, file, Role::Leader)?;
    let r = rings::<S>(hooks)?;
    let stats = SharedLinkStats::default();
    let stats_handle = stats.clone();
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
    c.operator
        .set_kinematics(operator::console::kinematics(cfg));
    let (control, rt) = spawn_control(
        "leader",
        side,
        r.control,
        cfg,
        epoch,
        c.stop_flag.clone(),
        c.stop_tx.clone(),
    )?;
    c.operator.set_realtime(rt);
    c.operator.set_epoch(epoch);
    c.tasks.push(tokio::spawn(link::serve(
        listener,
        udp,
        pcfg,
        r.net,
        stats,
        epoch,
        link::Handshakes {
            max_pending: ld.max_pending_handshakes as usize,
            max_pending_per_source: ld.max_pending_per_source as usize,
            rate_per_s: ld.handshake_rate_per_source,
            burst: ld.handshake_burst_per_source,
        },
        c.stop_tx.subscribe(),
    )));
    Ok(Running {
        operator: c.operator,
        operator_addr: c.operator_addr,
        link_addr: Some(link_addr),
        truth: r.truth,
        side: "leader",
        link_stats: stats_handle,
        epoch_unix_ns: epoch_unix_ns(epoch),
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
    let epoch = Instant::now();
    let fd = &cfg.follower_daemon;
    let (pcfg, link_auth) = protocol_config(cfg, file, Role::Follower)?;
    let r = rings::<S>(hooks)?;
    let stats = SharedLinkStats::default();
    let stats_handle = stats.clone();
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
    c.operator
        .set_kinematics(operator::console::kinematics(cfg));
    let (control, rt) = spawn_control(
        "follower",
        side,
        r.control,
        cfg,
        epoch,
        c.stop_flag.clone(),
        c.stop_tx.clone(),
    )?;
    c.operator.set_realtime(rt);
    c.operator.set_epoch(epoch);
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
        link::OnPartnerStop {
            mode: fd.on_leader_stop,
            stop: c.stop_tx.clone(),
        },
    )));
    Ok(Running {
        operator: c.operator,
        operator_addr: c.operator_addr,
        link_addr: None,
        truth: r.truth,
        side: "follower",
        link_stats: stats_handle,
        epoch_unix_ns: epoch_unix_ns(epoch),
        stop_tx: c.stop_tx,
        control: Some(control),
        tasks: c.tasks,
    })
}
