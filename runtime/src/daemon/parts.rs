//! The parts both daemons are assembled from, and how they start: the
//! wait-free rings between the control thread, the link task and the
//! operator endpoint; then the endpoint, the logger and the control thread,
//! in that order. The link task is the caller's ([`super::start`]).

use super::error::io;
use super::{DaemonError, Hooks, Running};
use crate::bridge::{CommandRequest, LinkAuth, LogEvent, Signals, Status, Truth};
use crate::config::SimConfig;
use crate::link::{NetPorts, SharedLinkStats};
use crate::node::{Ended, Node, Ports, Side, Timing, Waker};
use crate::operator::{self, Access, Operator};
use crate::realtime::{self, RealtimeReport};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;
use tracing::info;

/// A daemon's parts before anything runs.
pub(super) struct Parts<S: Side> {
    /// Control-clock time 0.
    pub epoch: Instant,
    /// The link's statistics, shared by the link task and the endpoint.
    pub stats: SharedLinkStats,
    net: NetPorts<S::Local, S::Remote>,
    control: Ports<S>,
    commands: rtrb::Producer<CommandRequest>,
    status: triple_buffer::Output<Status>,
    truth: triple_buffer::Output<Truth>,
    log: rtrb::Consumer<LogEvent>,
}

impl<S: Side> Parts<S> {
    /// Every ring and buffer, preallocated; the control clock starts now.
    ///
    /// # Errors
    /// [`DaemonError::Io`] if the wake-up socket pair cannot be made.
    pub fn new(hooks: Hooks) -> Result<Self, DaemonError> {
        let epoch = Instant::now();
        let signals = Arc::new(Signals::default());
        let (waker, wake_rx) = Waker::pair().map_err(io("wake-up socket pair"))?;
        let (in_tx, in_rx) = rtrb::RingBuffer::new(4096);
        let (out_tx, out_rx) = rtrb::RingBuffer::new(4096);
        let (cmd_tx, cmd_rx) = rtrb::RingBuffer::new(64);
        let (log_tx, log_rx) = rtrb::RingBuffer::new(1024);
        let (status_in, status_out) = triple_buffer::triple_buffer(&Status::default());
        let (truth_in, truth_out) = triple_buffer::triple_buffer(&Truth::default());
        Ok(Self {
            epoch,
            stats: SharedLinkStats::default(),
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

    /// Start the operator endpoint on `operator_addr` behind `access`, the
    /// logger and the control thread running `side`, as the daemon `name`
    /// (`"leader"`, `"follower"`). The caller then adds its link task to
    /// the returned [`Running`], with the link's ends of the rings returned
    /// beside it.
    ///
    /// # Errors
    /// [`DaemonError`] for the endpoint's socket or the control thread's
    /// real-time set-up under `"require"`.
    pub async fn start(
        self,
        name: &'static str,
        cfg: &SimConfig,
        (operator_addr, access): (&str, Access),
        link_auth: LinkAuth,
        side: S,
    ) -> Result<(Running, NetPorts<S::Local, S::Remote>), DaemonError> {
        let (stop_tx, stop_rx) = watch::channel(false);
        let operator = Arc::new(Operator::new(
            name,
            self.commands,
            self.status,
            self.stats.clone(),
            stop_tx.clone(),
            self.epoch,
        ));
        let c = common(
            name,
            operator_addr,
            access,
            operator,
            (stop_tx, stop_rx),
            self.log,
        )
        .await?;
        c.operator.set_link_auth(link_auth);
        c.operator
            .set_kinematics(operator::console::kinematics(cfg));
        let spawned = spawn_control(
            name,
            side,
            self.control,
            cfg,
            self.epoch,
            c.stop_flag.clone(),
            c.stop_tx.clone(),
        );
        let (control, rt) = match spawned {
            Ok(s) => s,
            Err(e) => {
                // The endpoint and the logger are already running, and the
                // operator holds a sender of the stop: stop them, or a host
                // of the daemon (the demo, a test) keeps an endpoint of a
                // daemon that never started.
                c.stop_tx.send_replace(true);
                return Err(e);
            }
        };
        c.operator.set_realtime(rt);
        let running = Running {
            operator: c.operator,
            operator_addr: c.operator_addr,
            link_addr: None,
            truth: self.truth,
            side: name,
            link_stats: self.stats,
            epoch_unix_ns: epoch_unix_ns(self.epoch),
            stop_tx: c.stop_tx,
            control: Some(control),
            tasks: c.tasks,
        };
        Ok((running, self.net))
    }
}

/// `epoch` as Unix time (ns).
fn epoch_unix_ns(epoch: Instant) -> u64 {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    now.saturating_sub(epoch.elapsed()).as_nanos() as u64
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

/// The endpoint, the stop signals and the tasks both daemons run.
struct Common {
    operator: Arc<Operator>,
    operator_addr: SocketAddr,
    stop_tx: watch::Sender<bool>,
    stop_flag: Arc<AtomicBool>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

/// Start the endpoint of `operator` and the logger; `stop` is the
/// daemon's stop signal, which the operator's `/stop` sends.
async fn common(
    side_name: &'static str,
    operator_addr: &str,
    access: Access,
    operator: Arc<Operator>,
    (stop_tx, mut stop_rx): (watch::Sender<bool>, watch::Receiver<bool>),
    log: rtrb::Consumer<LogEvent>,
) -> Result<Common, DaemonError> {
    let protection = if access.protected() {
        "bearer token"
    } else {
        "none (loopback)"
    };
    let stop_flag = Arc::new(AtomicBool::new(false));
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
