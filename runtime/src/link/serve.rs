//! The leader's session side and the follower's connect loop.
//!
//! The leader accepts and runs every handshake on its handshake thread
//! ([`super::handshakes`], `SCHED_OTHER`), without touching the control
//! thread, admitting them as [`Handshakes`] says; only an authenticated
//! connection reaches this runtime and competes for the single session
//! slot. If a session is live it is answered with `Close{Busy}` and the live
//! session is untouched.

use super::admission::Limits;
use super::datagram::Udp;
use super::handshakes::{self, Authenticated};
use super::session::{link_loss_taken, session};
use super::wire::{handshake, user_timeout, Wire};
use super::{lock, now_us, Ended, Net, NetPorts, OnPartnerStop, SharedLinkStats, WireState};
use crate::config::OnLeaderStop;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_protocol::session::{Config, Connection};
use teleop_protocol::CloseCode;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch};
use tracing::{error, info, warn};

/// Fresh random bytes: a connection's Noise ephemeral key.
fn ephemeral() -> [u8; 32] {
    rand::random()
}

/// How the leader admits handshakes (`[leader_daemon]`, `PROTOCOL.md` §3.7).
#[derive(Debug, Clone, Copy)]
pub struct Handshakes {
    /// Pending handshakes and lingering sockets in all; a new connection
    /// beyond this evicts the least advanced one.
    pub max_pending: usize,
    /// The same, per source address (an IPv4 address or an IPv6 /64).
    pub max_pending_per_source: usize,
    /// Noise handshakes a source may start per second; beyond, a connection
    /// is closed before its Noise message is read.
    pub rate_per_s: f64,
    /// ... and in a burst.
    pub burst: u32,
}

/// The leader: handshakes on their own thread, sessions here. `udp` is
/// the datagram socket on the link address ([`super::bind_datagrams`]) when
/// `link.transport = "udp"`.
#[allow(clippy::too_many_arguments)]
pub async fn serve<L: WireState, R: WireState>(
    listener: TcpListener,
    udp: Option<std::net::UdpSocket>,
    cfg: Config,
    ports: NetPorts<L, R>,
    stats: SharedLinkStats,
    epoch: Instant,
    admission: Handshakes,
    mut stop: watch::Receiver<bool>,
) {
    let mut net = match Net::new(ports) {
        Ok(n) => n,
        Err(e) => {
            error!(event = "link", error = %e, "wake-up socket unusable: not serving");
            return;
        }
    };
    match udp.map(tokio::net::UdpSocket::from_std).transpose() {
        Ok(u) => net.udp = u.map(Arc::new),
        Err(e) => {
            error!(event = "link", error = %e, "datagram socket unusable: not serving");
            return;
        }
    }
    let (tx, mut rx) = mpsc::channel::<Authenticated>(4);
    let limits = Limits {
        max_pending: admission.max_pending,
        max_pending_per_source: admission.max_pending_per_source,
        rate_per_s: admission.rate_per_s,
        burst: f64::from(admission.burst),
    };
    let live = Arc::new(AtomicBool::new(false));
    let thread = match listener.into_std().and_then(|l| {
        handshakes::start(
            l,
            cfg,
            limits,
            stats.clone(),
            live.clone(),
            epoch,
            stop.clone(),
            tx,
        )
    }) {
        Ok(t) => t,
        Err(e) => {
            error!(event = "link", error = %e, "handshake thread not started: not serving");
            return;
        }
    };
    let slot = Arc::new(tokio::sync::Mutex::new(net));
    let idle = {
        let slot = slot.clone();
        let mut stop = stop.clone();
        tokio::spawn(async move {
            let mut t = tokio::time::interval(Duration::from_millis(5));
            loop {
                tokio::select! {
                    _ = t.tick() => if let Ok(mut n) = slot.try_lock() { n.drain() },
                    _ = stop.changed() => break,
                }
            }
        })
    };
    loop {
        let a = tokio::select! {
            a = rx.recv() => a,
            _ = stop.changed() => break,
        };
        let Some(a) = a else { break };
        let (stats, stop, slot, live) = (stats.clone(), stop.clone(), slot.clone(), live.clone());
        tokio::spawn(async move { serve_one(a, (slot, live), stats, epoch, stop).await });
    }
    idle.abort();
    drop(rx);
    let _ = tokio::task::spawn_blocking(move || thread.join()).await;
    // Let a live session finish its graceful close.
    let _ = tokio::time::timeout(Duration::from_secs(2), slot.lock()).await;
}

/// Clears the live-session flag when the session ends, however it ends.
struct Live(Arc<AtomicBool>);

impl Drop for Live {
    fn drop(&mut self) {
        self.0.store(false, Ordering::Release);
    }
}

/// One authenticated follower: the session if the slot is free, else
/// `Close{Busy}`. `live` is set while a session holds the slot.
async fn serve_one<L: WireState, R: WireState>(
    a: Authenticated,
    (slot, live): (Arc<tokio::sync::Mutex<Net<L, R>>>, Arc<AtomicBool>),
    stats: SharedLinkStats,
    epoch: Instant,
    mut stop: watch::Receiver<bool>,
) {
    let Authenticated { stream, mut conn } = a;
    let Ok(stream) = TcpStream::from_std(stream) else {
        return;
    };
    let mut w = Wire::new(stream, user_timeout(conn.config().parameters.watchdog_ms));
    // The handshake thread already answered Busy in place of Authorised
    // if a session was live; this is for one that became live since. The
    // idle task takes the slot for a few microseconds every 5 ms to drain
    // the rings; only a live session holds it longer. Wait out the former,
    // so an honest follower is never told Busy with no session, but answer
    // at once when a session is live: the turned-away follower's states,
    // sent from `Authorised` until the `Close` reaches it, arrive on the
    // live session's datagram socket as rejections.
    let net = if live.load(Ordering::Acquire) {
        None
    } else {
        tokio::time::timeout(Duration::from_millis(20), slot.lock_owned())
            .await
            .ok()
    };
    let Some(mut net) = net else {
        lock(&stats).refused_connections += 1;
        warn!(event = "link", peer = %w.peer, "authenticated follower refused: a session is live");
        conn.close(CloseCode::Busy);
        let _ = w.flush(&mut conn);
        w.finish();
        return;
    };
    live.store(true, Ordering::Release);
    let _live = Live(live);
    link_loss_taken(net.ports.signals.clone()).await;
    let udp = net.udp.clone().map(Udp::leader);
    session(w, udp, conn, &mut net, &stats, epoch, &mut stop).await;
}

/// Whether sessions under `cfg` carry their states in datagrams.
fn conn_is_datagram(cfg: &Config) -> bool {
    cfg.parameters.transport == teleop_protocol::params::TRANSPORT_UDP
}

/// The follower's connect loop: reconnects with exponential backoff after every
/// loss; the amplifiers stay down until the operator acts.
pub async fn connect<L: WireState, R: WireState>(
    addr: String,
    cfg: Config,
    ports: NetPorts<L, R>,
    stats: SharedLinkStats,
    epoch: Instant,
    backoff: (Duration, Duration),
    on_stop: OnPartnerStop,
) {
    let mut stop = on_stop.stop.subscribe();
    let mut net = match Net::new(ports) {
        Ok(n) => n,
        Err(e) => {
            error!(event = "link", error = %e, "wake-up socket unusable: not connecting");
            return;
        }
    };
    let mut delay = backoff.0;
    loop {
        if *stop.borrow() {
            break;
        }
        net.drain();
        link_loss_taken(net.ports.signals.clone()).await;
        let attempt = tokio::select! {
            c = tokio::time::timeout(Duration::from_secs(2), TcpStream::connect(&addr)) => c,
            _ = stop.changed() => break,
        };
        match attempt {
            Ok(Ok(stream)) => {
                info!(event = "link", leader = %addr, "connected; handshake");
                let udp = if conn_is_datagram(&cfg) {
                    match stream.peer_addr().and_then(Udp::follower) {
                        Ok(u) => Some(u),
                        Err(e) => {
                            error!(event = "link", leader = %addr, error = %e, "link.transport = \"udp\": no datagram socket towards the leader; retrying");
                            drop(stream);
                            tokio::select! {
                                _ = tokio::time::sleep(delay) => {}
                                _ = stop.changed() => break,
                            }
                            delay = (delay * 2).min(backoff.1);
                            continue;
                        }
                    }
                } else {
                    None
                };
                let mut w = Wire::new(stream, user_timeout(cfg.parameters.watchdog_ms));
                let mut conn = Connection::client(cfg.clone(), ephemeral(), now_us(epoch));
                let before = lock(&stats).sessions;
                let mut hs_stop = stop.clone();
                let stopped = async move {
                    let _ = hs_stop.wait_for(|s| *s).await;
                };
                // Authorised or not, the session loop reports the outcome.
                handshake(&mut w, &mut conn, epoch, stopped, &mut ()).await;
                let ended = session(w, udp, conn, &mut net, &stats, epoch, &mut stop).await;
                match ended {
                    Ended::Stopped => break,
                    Ended::PartnerStopped if on_stop.mode == OnLeaderStop::Exit => {
                        info!(event = "stop", leader = %addr, "the leader stopped the session and follower_daemon.on_leader_stop = \"exit\": stopping this follower too");
                        on_stop.stop.send_replace(true);
                        break;
                    }
                    Ended::PartnerStopped => {
                        info!(event = "link", leader = %addr, "the leader stopped the session; reconnecting until it is back (follower_daemon.on_leader_stop = \"reconnect\"; \"exit\" stops this follower instead)")
                    }
                    Ended::Lost | Ended::Busy => {}
                }
                // A session resets the backoff, but not one the leader
                // turned away as Busy: its states, sent until the Close
                // arrived, reach the live session's socket as rejected
                // datagrams, so a retry must not come back at once.
                if lock(&stats).sessions > before && !matches!(ended, Ended::Busy) {
                    delay = backoff.0;
                }
            }
            Ok(Err(e)) => warn!(event = "link", leader = %addr, error = %e, "connect failed"),
            Err(_) => warn!(event = "link", leader = %addr, "connect timed out"),
        }
        if *stop.borrow() {
            break;
        }
        info!(
            event = "link",
            retry_ms = delay.as_millis() as u64,
            "reconnecting"
        );
        tokio::select! {
            _ = tokio::time::sleep(delay) => {}
            _ = stop.changed() => break,
        }
        delay = (delay * 2).min(backoff.1);
    }
}
