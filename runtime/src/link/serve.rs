//! The leader's accept loop and the follower's connect loop.
//!
//! The leader runs every handshake in its own task, without touching the
//! control thread, up to [`Handshakes::max_pending`] at once; when the limit
//! is reached the oldest pending handshake is evicted, so idle or slow
//! connections can never keep an honest follower out. Only an authenticated
//! handshake competes for the single session slot; if a session is live it
//! is answered with `Close{Busy}` and the live session is untouched.

use super::session::{link_loss_taken, session};
use super::wire::{handshake, Wire};
use super::{lock, now_us, Ended, Net, NetPorts, SharedLinkStats};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use teleop_protocol::message::{FollowerState, LeaderState};
use teleop_protocol::session::{Config, Connection, Event};
use teleop_protocol::CloseCode;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{oneshot, watch};
use tracing::{error, info, warn};

/// Fresh random bytes: a connection's Noise ephemeral key.
fn ephemeral() -> [u8; 32] {
    rand::random()
}

/// How the leader admits handshakes.
#[derive(Debug, Clone, Copy)]
pub struct Handshakes {
    /// Handshakes allowed to run side by side; a new connection beyond this
    /// evicts the oldest pending one.
    pub max_pending: usize,
}

/// The pending handshakes, oldest first; dropping a sender evicts its task.
#[derive(Default)]
struct Pending {
    next: u64,
    queue: VecDeque<(u64, oneshot::Sender<()>)>,
}

impl Pending {
    fn admit(&mut self, max: usize) -> (u64, oneshot::Receiver<()>, Option<u64>) {
        let evicted = (self.queue.len() >= max)
            .then(|| self.queue.pop_front().map(|(id, _)| id))
            .flatten();
        let (tx, rx) = oneshot::channel();
        self.next += 1;
        self.queue.push_back((self.next, tx));
        (self.next, rx, evicted)
    }

    fn done(&mut self, id: u64) {
        self.queue.retain(|(i, _)| *i != id);
    }
}

fn pending(p: &Mutex<Pending>) -> std::sync::MutexGuard<'_, Pending> {
    p.lock().unwrap_or_else(|e| e.into_inner())
}

/// Log why a handshake did not authenticate (the leader's log is the only
/// place that says which of the refusals it was).
fn log_refusal(conn: &mut Connection, peer: &str) {
    while let Some(e) = conn.poll_event() {
        match e {
            Event::Closed { code, by_peer } => {
                warn!(event = "link", peer, code = ?code, by_peer, "handshake refused")
            }
            Event::ParameterMismatch(m) => {
                error!(event = "link", peer, mismatch = %m, "refused: the two sides are configured differently: {m}")
            }
            Event::Rejected(err) => {
                warn!(event = "rejected", peer, error = %err, "handshake frame rejected")
            }
            Event::Refused(r) => {
                // The wire said only `Refused`; this is the one place that says which.
                warn!(event = "link", peer, refusal = %r, "follower refused: {r}")
            }
            _ => {}
        }
    }
}

/// The leader's accept loop.
pub async fn serve(
    listener: TcpListener,
    cfg: Config,
    ports: NetPorts<LeaderState, FollowerState>,
    stats: SharedLinkStats,
    epoch: Instant,
    admission: Handshakes,
    mut stop: watch::Receiver<bool>,
) {
    let net = match Net::new(ports) {
        Ok(n) => n,
        Err(e) => {
            error!(event = "link", error = %e, "wake-up socket unusable: not serving");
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
    let queue = Arc::new(Mutex::new(Pending::default()));
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            _ = stop.changed() => break,
        };
        let (stream, addr) = match accepted {
            Ok(a) => a,
            Err(e) => {
                // Out of file descriptors (EMFILE) and the like: the error
                // repeats at once, so back off rather than spin on a
                // real-time thread (at most 10 log lines a second).
                warn!(event = "link", error = %e, "accept failed; retrying in 100 ms");
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        let (id, evict, evicted) = pending(&queue).admit(admission.max_pending.max(1));
        if let Some(old) = evicted {
            lock(&stats).refused_connections += 1;
            warn!(
                event = "link",
                evicted = old,
                limit = admission.max_pending,
                "too many pending handshakes: the oldest is dropped"
            );
        }
        info!(event = "link", peer = %addr, "connection; handshake");
        let (stats, stop, cfg, slot, queue) = (
            stats.clone(),
            stop.clone(),
            cfg.clone(),
            slot.clone(),
            queue.clone(),
        );
        tokio::spawn(async move {
            serve_one(stream, cfg, slot, stats, epoch, stop, evict).await;
            pending(&queue).done(id);
        });
    }
    idle.abort();
    // Let a live session finish its graceful close.
    let _ = tokio::time::timeout(Duration::from_secs(2), slot.lock()).await;
}

async fn serve_one(
    stream: TcpStream,
    cfg: Config,
    slot: Arc<tokio::sync::Mutex<Net<LeaderState, FollowerState>>>,
    stats: SharedLinkStats,
    epoch: Instant,
    mut stop: watch::Receiver<bool>,
    evict: oneshot::Receiver<()>,
) {
    let mut w = Wire::new(stream);
    let mut conn = Connection::server(cfg, ephemeral(), rand::random(), now_us(epoch));
    let evicted = async {
        let _ = evict.await;
    };
    if !handshake(&mut w, &mut conn, epoch, evicted).await {
        log_refusal(&mut conn, &w.peer);
        let _ = w.flush(&mut conn);
        w.finish();
        return;
    }
    // The idle task takes the slot for a few microseconds every 5 ms to
    // drain the rings; only a live session holds it longer. Wait out the
    // former, so an honest follower is never told Busy with no session.
    let Ok(mut net) = tokio::time::timeout(Duration::from_millis(20), slot.lock_owned()).await
    else {
        lock(&stats).refused_connections += 1;
        warn!(event = "link", peer = %w.peer, "authenticated follower refused: a session is live");
        conn.close(CloseCode::Busy);
        let _ = w.flush(&mut conn);
        w.finish();
        return;
    };
    link_loss_taken(net.ports.signals.clone()).await;
    session(w, conn, &mut net, &stats, epoch, &mut stop).await;
}

/// The follower's connect loop: reconnects with exponential backoff after every
/// loss; the amplifiers stay down until the operator acts.
pub async fn connect(
    addr: String,
    cfg: Config,
    ports: NetPorts<FollowerState, LeaderState>,
    stats: SharedLinkStats,
    epoch: Instant,
    backoff: (Duration, Duration),
    mut stop: watch::Receiver<bool>,
) {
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
                let mut w = Wire::new(stream);
                let mut conn = Connection::client(cfg.clone(), ephemeral(), now_us(epoch));
                let before = lock(&stats).sessions;
                let mut hs_stop = stop.clone();
                let stopped = async move {
                    let _ = hs_stop.wait_for(|s| *s).await;
                };
                // Authorised or not, the session loop reports the outcome.
                handshake(&mut w, &mut conn, epoch, stopped).await;
                if session(w, conn, &mut net, &stats, epoch, &mut stop).await == Ended::Stopped {
                    break;
                }
                if lock(&stats).sessions > before {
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
