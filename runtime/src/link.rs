//! The network side of a daemon (tokio): the leader's accept loop serving one
//! follower at a time, the follower's connect loop with backoff, and the
//! session task that drives a sans-IO [`Connection`] over a TCP stream.

use crate::bridge::{Inbound, Outbound};
use crate::stats::LinkStats;
use rtrb::{Consumer, Producer};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use teleop_protocol::frame;
use teleop_protocol::message::{FollowerState, LeaderState, Message};
use teleop_protocol::safety::Fault;
use teleop_protocol::session::{Config, Connection, Event};
use teleop_protocol::CloseCode;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;
use tracing::{info, warn};

/// A state type that travels in session frames.
pub trait WireState: Copy + Send + 'static {
    /// As a message.
    fn into_message(self) -> Message;
    /// From a received event.
    fn from_event(e: &Event) -> Option<Self>;
    /// The leader's timestamp a follower state echoes (for the round trip).
    fn echo_us(&self) -> Option<u64>;
}

impl WireState for LeaderState {
    fn into_message(self) -> Message {
        Message::LeaderState(self)
    }
    fn from_event(e: &Event) -> Option<Self> {
        match e {
            Event::Leader(s) => Some(*s),
            _ => None,
        }
    }
    fn echo_us(&self) -> Option<u64> {
        None
    }
}

impl WireState for FollowerState {
    fn into_message(self) -> Message {
        Message::FollowerState(self)
    }
    fn from_event(e: &Event) -> Option<Self> {
        match e {
            Event::Follower(s) => Some(*s),
            _ => None,
        }
    }
    fn echo_us(&self) -> Option<u64> {
        (self.echo_time_us > 0).then_some(self.echo_time_us)
    }
}

/// The network's ends of the exchange with the control thread.
pub struct NetPorts<L, R> {
    /// To the control thread.
    pub inbound: Producer<Inbound<R>>,
    /// From the control thread.
    pub outbound: Consumer<Outbound<L>>,
}

/// Shared link statistics (read by the operator endpoint; never touched by the control thread).
pub type SharedLinkStats = Arc<Mutex<LinkStats>>;

fn now_us(epoch: Instant) -> u64 {
    epoch.elapsed().as_micros() as u64
}

fn lock(stats: &SharedLinkStats) -> std::sync::MutexGuard<'_, LinkStats> {
    stats.lock().unwrap_or_else(|p| p.into_inner())
}

/// How a session ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// The connection failed or was closed; the cause is reported to the control thread.
    Lost,
    /// We stopped gracefully.
    Stopped,
}

/// Drive one connection until it ends. Reports link up/down to the control thread.
pub async fn session<L: WireState, R: WireState>(
    stream: TcpStream,
    mut conn: Connection,
    ports: &mut NetPorts<L, R>,
    stats: &SharedLinkStats,
    epoch: Instant,
    stop: &mut watch::Receiver<bool>,
) -> Ended {
    let _ = stream.set_nodelay(true);
    let peer = stream
        .peer_addr()
        .map(|a| a.to_string())
        .unwrap_or_default();
    let (mut rd, mut wr) = stream.into_split();
    let mut buf = vec![0u8; 8192];
    let mut tick = tokio::time::interval(Duration::from_millis(1));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut authorised = false;
    let mut ended: Option<(Ended, Fault)> = None;
    let mut last_counters = conn.counters();
    let mut last_echo = 0u64;
    let mut stopping = false;
    while ended.is_none() {
        tokio::select! {
            r = rd.read(&mut buf) => match r {
                Ok(0) | Err(_) => {
                    if !conn.is_closed() {
                        warn!(event = "link", peer = %peer, "connection closed or reset by peer");
                    }
                    ended = Some((Ended::Lost, Fault::ConnectionLost));
                }
                Ok(n) => conn.handle_bytes(&buf[..n], now_us(epoch)),
            },
            _ = tick.tick() => {
                conn.handle_timeout(now_us(epoch));
                while let Ok(o) = ports.outbound.pop() {
                    match o {
                        Outbound::State(s) if authorised => {
                            if let Err(e) = conn.send(&s.into_message()) {
                                warn!(event = "invalid-data", direction = "send", error = %e, "state not sent");
                            }
                        }
                        Outbound::State(_) => {}
                        Outbound::SwitchOff => { let _ = conn.send(&Message::SwitchOff); }
                        Outbound::Shutdown => {
                            let _ = conn.send(&Message::Shutdown { reason: CloseCode::Normal });
                            conn.close(CloseCode::Normal);
                            stopping = true;
                        }
                        Outbound::Close(code) => conn.close(code),
                    }
                }
            },
            _ = stop.changed(), if !stopping => {
                // The control thread sends Shutdown when it stops; wait for it.
                stopping = true;
            },
        }
        while let Some(bytes) = conn.poll_transmit() {
            if wr.write_all(&bytes).await.is_err() {
                ended.get_or_insert((Ended::Lost, Fault::ConnectionLost));
                break;
            }
        }
        while let Some(e) = conn.poll_event() {
            match &e {
                Event::Authorised { peer: id } => {
                    authorised = true;
                    lock(stats).sessions += 1;
                    info!(event = "link", status = "green", peer = %peer, identity = %id, "link up: session authorised");
                    let _ = ports.inbound.push(Inbound::LinkUp);
                }
                Event::PartnerSwitchOff => {
                    info!(event = "partner", "partner switched off");
                    let _ = ports.inbound.push(Inbound::PartnerSwitchOff);
                }
                Event::PartnerShutdown(reason) => {
                    info!(event = "partner", reason = ?reason, "partner shut down");
                    let _ = ports.inbound.push(Inbound::PartnerShutdown);
                }
                Event::Rejected(err) => warn!(event = "rejected", error = %err, "frame rejected"),
                Event::InvalidData(v) => {
                    warn!(event = "invalid-data", direction = "receive", error = %v, "state not used")
                }
                Event::Closed { code, by_peer } => {
                    let who = if *by_peer { "peer" } else { "us" };
                    if *code == CloseCode::Normal {
                        info!(event = "link", status = "red", code = ?code, by = who, "session closed");
                    } else {
                        warn!(event = "link", status = "red", code = ?code, by = who, "session closed");
                    }
                    let kind = if stopping {
                        Ended::Stopped
                    } else {
                        Ended::Lost
                    };
                    ended.get_or_insert((kind, Fault::Closed(*code)));
                }
                _ => {
                    if let Some(r) = R::from_event(&e) {
                        if let Some(echo) = r.echo_us() {
                            if echo != last_echo {
                                last_echo = echo;
                                let rtt = now_us(epoch).saturating_sub(echo);
                                lock(stats).rtt.record(rtt as f64);
                            }
                        }
                        let _ = ports.inbound.push(Inbound::Remote(r));
                    }
                }
            }
        }
        let c = conn.counters();
        {
            let mut s = lock(stats);
            s.sent += c.sent - last_counters.sent;
            s.received += c.received - last_counters.received;
            s.rejected += c.rejected - last_counters.rejected;
            s.invalid += c.invalid - last_counters.invalid;
        }
        last_counters = c;
    }
    // Lingering close: send FIN, then drain until the peer's FIN. Closing a
    // socket with unread data makes the kernel send RST, which can destroy our
    // last frames (Shutdown, Close) before the peer has read them.
    // The drain runs detached, so the leader's session slot frees at once.
    let _ = wr.shutdown().await;
    tokio::spawn(async move {
        let _ = tokio::time::timeout(Duration::from_millis(500), async {
            while matches!(rd.read(&mut buf).await, Ok(n) if n > 0) {}
        })
        .await;
        drop(wr);
    });
    let (kind, fault) = ended.unwrap_or((Ended::Lost, Fault::ConnectionLost));
    let _ = ports.inbound.push(Inbound::LinkDown(fault));
    kind
}

/// Random bytes for nonces and puzzles.
fn nonce() -> [u8; 32] {
    rand::random()
}

/// Discard what the control thread sends while there is no session.
fn drain<L, R>(ports: &mut NetPorts<L, R>) {
    while ports.outbound.pop().is_ok() {}
}

/// The leader's accept loop: one session at a time; a second connection is
/// answered with `Close{Busy}` and dropped, without touching the live session.
pub async fn serve(
    listener: TcpListener,
    cfg: Config,
    ports: NetPorts<LeaderState, FollowerState>,
    stats: SharedLinkStats,
    epoch: Instant,
    mut stop: watch::Receiver<bool>,
) {
    let ports = Arc::new(tokio::sync::Mutex::new(ports));
    let idle = {
        let ports = ports.clone();
        let mut stop = stop.clone();
        tokio::spawn(async move {
            let mut t = tokio::time::interval(Duration::from_millis(5));
            loop {
                tokio::select! {
                    _ = t.tick() => if let Ok(mut p) = ports.try_lock() { drain(&mut p) },
                    _ = stop.changed() => break,
                }
            }
        })
    };
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            _ = stop.changed() => break,
        };
        let Ok((stream, addr)) = accepted else {
            continue;
        };
        let Ok(mut guard) = ports.clone().try_lock_owned() else {
            lock(&stats).refused_connections += 1;
            warn!(event = "link", peer = %addr, "second follower refused: a session is live");
            tokio::spawn(refuse_busy(stream));
            continue;
        };
        info!(event = "link", peer = %addr, "follower connected; handshake");
        let conn = Connection::server(cfg.clone(), nonce(), rand::random(), now_us(epoch));
        let stats = stats.clone();
        let mut stop = stop.clone();
        tokio::spawn(async move {
            session(stream, conn, &mut guard, &stats, epoch, &mut stop).await;
        });
    }
    idle.abort();
    // Let a live session finish its graceful close.
    let _ = tokio::time::timeout(Duration::from_secs(2), ports.lock()).await;
}

async fn refuse_busy(mut stream: TcpStream) {
    let mut b = [0u8; 16];
    if let Ok(body) = (Message::Close {
        code: CloseCode::Busy,
    })
    .encode(&mut b)
    {
        let _ = stream.write_all(&frame::encode(body)).await;
    }
    let _ = stream.shutdown().await;
}

/// The follower's connect loop: reconnects with exponential backoff after every
/// loss; the amplifiers stay down until the operator acts.
pub async fn connect(
    addr: String,
    cfg: Config,
    mut ports: NetPorts<FollowerState, LeaderState>,
    stats: SharedLinkStats,
    epoch: Instant,
    backoff: (Duration, Duration),
    mut stop: watch::Receiver<bool>,
) {
    let mut delay = backoff.0;
    loop {
        if *stop.borrow() {
            break;
        }
        drain(&mut ports);
        let attempt = tokio::select! {
            c = tokio::time::timeout(Duration::from_secs(2), TcpStream::connect(&addr)) => c,
            _ = stop.changed() => break,
        };
        match attempt {
            Ok(Ok(stream)) => {
                info!(event = "link", leader = %addr, "connected; handshake");
                let conn = Connection::client(cfg.clone(), nonce(), now_us(epoch));
                let before = lock(&stats).sessions;
                if session(stream, conn, &mut ports, &stats, epoch, &mut stop).await
                    == Ended::Stopped
                {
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
