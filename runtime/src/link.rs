//! The network side of a daemon (tokio): the leader's accept loop serving one
//! follower at a time, the follower's connect loop with backoff, and the
//! session task that drives a sans-IO [`Connection`] over a TCP stream.

use crate::bridge::{Inbound, Outbound, Signals};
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
use tokio::net::tcp::OwnedWriteHalf;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch};
use tracing::{error, info, warn};

/// A state type that travels in session frames.
pub trait WireState: Copy + Send + 'static {
    /// As a message.
    fn into_message(self) -> Message;
    /// From a received event.
    fn from_event(e: &Event) -> Option<Self>;
    /// Our own timestamp that the partner's state echoes, and how long the
    /// partner held it (µs), for the round trip.
    fn echo_us(&self) -> Option<(u64, u64)>;
    /// The sender's timestamp (µs).
    fn time_us(&self) -> u64;
    /// The timestamp of the partner's that this state echoes (µs).
    fn echoed(&self) -> u64;
    /// Stamp how long the echoed timestamp was held before sending (µs).
    fn set_echo_delay(&mut self, us: u32);
}

macro_rules! wire_state_times {
    () => {
        fn echo_us(&self) -> Option<(u64, u64)> {
            (self.echo_time_us > 0).then_some((self.echo_time_us, u64::from(self.echo_delay_us)))
        }
        fn time_us(&self) -> u64 {
            self.time_us
        }
        fn echoed(&self) -> u64 {
            self.echo_time_us
        }
        fn set_echo_delay(&mut self, us: u32) {
            self.echo_delay_us = us;
        }
    };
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
    wire_state_times!();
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
    wire_state_times!();
}

/// The network's ends of the exchange with the control thread.
pub struct NetPorts<L, R> {
    /// To the control thread.
    pub inbound: Producer<Inbound<R>>,
    /// From the control thread.
    pub outbound: Consumer<Outbound<L>>,
    /// Flags shared with the control thread that cannot be dropped.
    pub signals: Arc<Signals>,
    /// The control thread's wake-ups (one datagram per state it pushed).
    pub wake: std::os::unix::net::UnixDatagram,
}

/// Shared link statistics (read by the operator endpoint; never touched by the control thread).
pub type SharedLinkStats = Arc<Mutex<LinkStats>>;

/// Frames the session may queue for the writer task before it gives up on a
/// peer that does not read: 64 frames are 64 ms of state at 1 kHz.
const SEND_QUEUE: usize = 64;

/// Ring slots kept free for the control events (link up/down, partner
/// switch-off and shutdown): states are not pushed into the last ones.
const RESERVED_SLOTS: usize = 8;

/// Timer for the watchdog and the handshake deadline; sending is driven by
/// the control thread's wake-ups, not by this.
const TIMER: Duration = Duration::from_millis(2);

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

/// The network task's side of the exchange, with the wake-up socket in tokio.
struct Net<L, R> {
    ports: NetPorts<L, R>,
    wake: tokio::net::UnixDatagram,
}

impl<L, R> Net<L, R> {
    fn new(ports: NetPorts<L, R>) -> std::io::Result<Self> {
        let wake = tokio::net::UnixDatagram::from_std(ports.wake.try_clone()?)?;
        Ok(Self { ports, wake })
    }

    /// A control event: never dropped silently. The reserve keeps room for it;
    /// if even that is gone the control thread has stopped draining, which
    /// its own staleness watchdog and the link-lost flag cover.
    fn event(&mut self, e: Inbound<R>) {
        if self.ports.inbound.push(e).is_err() {
            warn!(
                event = "link",
                "control ring full: event not delivered; the control thread's watchdog covers it"
            );
        }
    }

    /// Discard what the control thread sent while there is no session.
    fn drain(&mut self) {
        while self.ports.outbound.pop().is_ok() {}
        let mut b = [0u8; 64];
        while self.wake.try_recv(&mut b).is_ok() {}
    }
}

/// Wait until the control thread has taken the previous session's loss, so
/// that it can never see a new link-up before the old link-down.
async fn link_loss_taken(signals: Arc<Signals>) {
    while signals.link_lost_pending() {
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
}

/// The writer: moves queued frames to the socket, so that a peer that stops
/// reading blocks only this task, never the watchdog.
async fn writer(mut wr: OwnedWriteHalf, mut rx: mpsc::Receiver<Vec<u8>>) -> OwnedWriteHalf {
    while let Some(bytes) = rx.recv().await {
        if wr.write_all(&bytes).await.is_err() {
            break;
        }
    }
    wr
}

/// What the session loop does next.
enum Wakeup {
    Read(std::io::Result<usize>),
    Control,
    Timer,
    Stop,
}

/// Drive one connection until it ends. Reports link up/down to the control thread.
async fn session<L: WireState, R: WireState>(
    stream: TcpStream,
    mut conn: Connection,
    net: &mut Net<L, R>,
    stats: &SharedLinkStats,
    epoch: Instant,
    stop: &mut watch::Receiver<bool>,
) -> Ended {
    if let Err(e) = stream.set_nodelay(true) {
        warn!(event = "link", error = %e, "TCP_NODELAY not set");
    }
    let peer = stream
        .peer_addr()
        .map(|a| a.to_string())
        .unwrap_or_default();
    // Requests left from before this session do not apply to it.
    net.ports.signals.take_close();
    net.ports.signals.take_switch_off();
    net.drain();
    let (mut rd, wr) = stream.into_split();
    let (tx, rx) = mpsc::channel::<Vec<u8>>(SEND_QUEUE);
    let writer = tokio::spawn(writer(wr, rx));
    let mut buf = vec![0u8; 8192];
    let mut wake_buf = [0u8; 64];
    let mut timer = tokio::time::interval(TIMER);
    timer.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut authorised = false;
    let mut ended: Option<(Ended, Fault)> = None;
    let mut last_counters = conn.counters();
    let mut last_echo = 0u64;
    // When the partner's latest timestamps arrived (theirs, our µs), for the
    // hold time stamped on our echo of them.
    let mut arrivals = [(0u64, 0u64); 8];
    let mut next_arrival = 0usize;
    let mut stopping = false;
    let mut shutdown_sent = false;
    while ended.is_none() {
        let w = tokio::select! {
            r = rd.read(&mut buf) => Wakeup::Read(r),
            _ = net.wake.recv(&mut wake_buf) => Wakeup::Control,
            _ = timer.tick() => Wakeup::Timer,
            _ = stop.changed(), if !stopping => Wakeup::Stop,
        };
        let now = now_us(epoch);
        match w {
            Wakeup::Read(Ok(0) | Err(_)) => {
                if !conn.is_closed() {
                    warn!(event = "link", peer = %peer, "connection closed or reset by peer");
                }
                ended = Some((Ended::Lost, Fault::ConnectionLost));
            }
            Wakeup::Read(Ok(n)) => conn.handle_bytes(&buf[..n], now),
            Wakeup::Control => while net.wake.try_recv(&mut wake_buf).is_ok() {},
            Wakeup::Timer => conn.handle_timeout(now),
            // The control thread raises the shutdown signal when it stops; wait for it.
            Wakeup::Stop => stopping = true,
        }
        // What the control thread asked for, then its states.
        let signals = &net.ports.signals;
        if let Some(code) = signals.take_close() {
            conn.close(code);
        }
        if signals.take_switch_off() && authorised {
            send(&mut conn, &Message::SwitchOff);
        }
        if signals.shutdown_requested() && !shutdown_sent {
            shutdown_sent = true;
            stopping = true;
            if authorised {
                send(
                    &mut conn,
                    &Message::Shutdown {
                        reason: CloseCode::Normal,
                    },
                );
            }
            conn.close(CloseCode::Normal);
        }
        while let Ok(Outbound::State(mut s)) = net.ports.outbound.pop() {
            if authorised && !conn.is_closed() {
                if let Some(&(_, at)) = arrivals.iter().find(|a| a.0 == s.echoed() && a.0 > 0) {
                    let held = now_us(epoch).saturating_sub(at);
                    s.set_echo_delay(held.min(u64::from(u32::MAX)) as u32);
                }
                send(&mut conn, &s.into_message());
            }
        }
        while let Some(bytes) = conn.poll_transmit() {
            match tx.try_send(bytes) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(_)) => {
                    warn!(event = "link", peer = %peer, queue = SEND_QUEUE, "the peer stopped reading: send queue full; closing");
                    ended.get_or_insert((Ended::Lost, Fault::SendQueueFull));
                    break;
                }
                Err(mpsc::error::TrySendError::Closed(_)) => {
                    ended.get_or_insert((Ended::Lost, Fault::ConnectionLost));
                    break;
                }
            }
        }
        while let Some(e) = conn.poll_event() {
            match &e {
                Event::Authorised { peer: id } => {
                    authorised = true;
                    lock(stats).sessions += 1;
                    info!(event = "link", status = "green", peer = %peer, identity = %id, "link up: session authorised");
                    net.event(Inbound::LinkUp);
                }
                Event::PartnerSwitchOff => {
                    info!(event = "partner", "partner switched off");
                    net.event(Inbound::PartnerSwitchOff);
                }
                Event::PartnerShutdown(reason) => {
                    info!(event = "partner", reason = ?reason, "partner shut down");
                    net.event(Inbound::PartnerShutdown);
                }
                Event::Rejected(err) => warn!(event = "rejected", error = %err, "frame rejected"),
                Event::InvalidData(v) => {
                    warn!(event = "invalid-data", direction = "receive", error = %v, "state not used")
                }
                Event::ParameterMismatch(m) => {
                    error!(event = "link", peer = %peer, mismatch = %m, "refused: the two sides are configured differently: {m}");
                    ended.get_or_insert((Ended::Lost, Fault::ParameterMismatch(*m)));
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
                        let now = now_us(epoch);
                        arrivals[next_arrival] = (r.time_us(), now);
                        next_arrival = (next_arrival + 1) % arrivals.len();
                        if let Some((echo, held)) = r.echo_us() {
                            if echo != last_echo {
                                last_echo = echo;
                                let rtt = now.saturating_sub(echo).saturating_sub(held);
                                lock(stats).rtt.record(rtt as f64);
                            }
                        }
                        // States never take the slots reserved for control events.
                        if net.ports.inbound.slots() > RESERVED_SLOTS {
                            let _stale_state_dropped = net.ports.inbound.push(Inbound::Remote(r));
                        }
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
    let (kind, fault) = ended.unwrap_or((Ended::Lost, Fault::ConnectionLost));
    net.event(Inbound::LinkDown(fault));
    net.ports.signals.set_link_lost();
    // Flush what is queued (our Close) within a bound, then a lingering close:
    // send FIN, then drain until the peer's FIN. Closing a socket with unread
    // data makes the kernel send RST, which can destroy our last frames
    // (Shutdown, Close) before the peer has read them. The drain runs
    // detached, so the leader's session slot frees at once.
    drop(tx);
    tokio::spawn(async move {
        if let Ok(Ok(mut wr)) = tokio::time::timeout(Duration::from_millis(200), writer).await {
            let _ = wr.shutdown().await;
            let _ = tokio::time::timeout(Duration::from_millis(500), async {
                while matches!(rd.read(&mut buf).await, Ok(n) if n > 0) {}
            })
            .await;
        }
    });
    kind
}

/// Queue a session message; a refusal (a state out of range) is logged, not sent.
fn send(conn: &mut Connection, m: &Message) {
    if let Err(e) = conn.send(m) {
        warn!(event = "invalid-data", direction = "send", error = %e, "not sent");
    }
}

/// Random bytes for nonces and puzzles.
fn nonce() -> [u8; 32] {
    rand::random()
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
    let net = match Net::new(ports) {
        Ok(n) => n,
        Err(e) => {
            error!(event = "link", error = %e, "wake-up socket unusable: not serving");
            return;
        }
    };
    let ports = Arc::new(tokio::sync::Mutex::new(net));
    let idle = {
        let ports = ports.clone();
        let mut stop = stop.clone();
        tokio::spawn(async move {
            let mut t = tokio::time::interval(Duration::from_millis(5));
            loop {
                tokio::select! {
                    _ = t.tick() => if let Ok(mut p) = ports.try_lock() { p.drain() },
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
        let stats = stats.clone();
        let mut stop = stop.clone();
        let cfg = cfg.clone();
        tokio::spawn(async move {
            link_loss_taken(guard.ports.signals.clone()).await;
            let conn = Connection::server(cfg, nonce(), rand::random(), now_us(epoch));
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
                let conn = Connection::client(cfg.clone(), nonce(), now_us(epoch));
                let before = lock(&stats).sessions;
                if session(stream, conn, &mut net, &stats, epoch, &mut stop).await == Ended::Stopped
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
