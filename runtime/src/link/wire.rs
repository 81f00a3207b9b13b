//! One TCP connection as the link tasks move bytes over it: the read half,
//! a writer task behind a bounded queue (so a peer that stops reading blocks
//! only the writer, never the watchdog), the handshake loop, and the
//! lingering close.

use super::{now_us, SEND_QUEUE};
use std::future::Future;
use std::time::{Duration, Instant};
use teleop_protocol::frame::MAX_PAYLOAD;
use teleop_protocol::safety::Fault;
use teleop_protocol::session::Connection;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::TcpStream;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use tracing::warn;

/// Kernel send buffer of a link socket (bytes; Linux doubles it): about 0.1 s
/// of state frames at 1 kHz.
const SEND_BUFFER: usize = 16 * 1024;

/// How often a handshake checks its deadline (`link.handshake_timeout_ms`,
/// at least 100 ms): it closes at most this late.
const HANDSHAKE_TIMER: Duration = Duration::from_millis(20);

/// Longest lingering close: our last frames flushed, then the peer's FIN awaited.
pub(super) const LINGER: Duration = Duration::from_millis(700);

/// A connection split for the link tasks.
pub(super) struct Wire {
    /// Read half.
    pub rd: OwnedReadHalf,
    /// Frames for the writer task (bounded: [`SEND_QUEUE`]).
    tx: mpsc::Sender<Vec<u8>>,
    writer: JoinHandle<OwnedWriteHalf>,
    /// Read buffer.
    pub buf: Vec<u8>,
    /// The peer's address, for logs.
    pub peer: String,
}

/// The writer: moves queued frames to the socket.
async fn writer(mut wr: OwnedWriteHalf, mut rx: mpsc::Receiver<Vec<u8>>) -> OwnedWriteHalf {
    while let Some(bytes) = rx.recv().await {
        if wr.write_all(&bytes).await.is_err() {
            break;
        }
    }
    wr
}

/// How long sent bytes may stay unacknowledged before the kernel ends the
/// connection (`TCP_USER_TIMEOUT`) for a session whose watchdog is
/// `watchdog_ms`: four watchdogs, and at least 2 s, so that two or more
/// retransmissions fit (Linux waits at least 200 ms for the first and
/// doubles the wait; on a path of 300 ms round trip the first waits about
/// 0.5 s). A UDP session's stream is quiet but for `SwitchOff`, `Shutdown`,
/// `Close` and the gain exchange (`PROTOCOL.md` §9.1): without it a path
/// that drops TCP but passes UDP would hold one of them back for the
/// kernel's default of about 15 minutes while the datagrams keep the
/// watchdog fed.
pub fn user_timeout(watchdog_ms: u32) -> Duration {
    Duration::from_millis(u64::from(watchdog_ms) * 4).max(Duration::from_secs(2))
}

impl Wire {
    /// Split `stream` and start its writer task; `user_timeout` as
    /// [`user_timeout`] gives.
    pub fn new(stream: TcpStream, user_timeout: Duration) -> Self {
        if let Err(e) = stream.set_nodelay(true) {
            warn!(event = "link", error = %e, "TCP_NODELAY not set");
        }
        if let Err(e) = socket2::SockRef::from(&stream).set_tcp_user_timeout(Some(user_timeout)) {
            warn!(event = "link", error = %e, "TCP_USER_TIMEOUT not set");
        }
        // A state frame is stale after one period: a kernel buffer of
        // megabytes only stores stale states and hides a peer that stopped
        // reading. Keep it small, so the bounded queue overflows in well under
        // a second.
        if let Err(e) = socket2::SockRef::from(&stream).set_send_buffer_size(SEND_BUFFER) {
            warn!(event = "link", error = %e, "send buffer size not set");
        }
        let peer = stream
            .peer_addr()
            .map(|a| a.to_string())
            .unwrap_or_default();
        let (rd, wr) = stream.into_split();
        let (tx, rx) = mpsc::channel(SEND_QUEUE);
        Self {
            rd,
            tx,
            writer: tokio::spawn(writer(wr, rx)),
            buf: vec![0u8; 8192],
            peer,
        }
    }

    /// Hand what the connection wants sent to the writer.
    ///
    /// # Errors
    /// [`Fault::SendQueueFull`] when the peer has stopped reading,
    /// [`Fault::ConnectionLost`] when the writer is gone.
    pub fn flush(&mut self, conn: &mut Connection) -> Result<(), Fault> {
        while let Some(bytes) = conn.poll_transmit() {
            match self.tx.try_send(bytes) {
                Ok(()) => {}
                Err(mpsc::error::TrySendError::Full(_)) => {
                    warn!(event = "link", peer = %self.peer, queue = SEND_QUEUE, "the peer stopped reading: send queue full; closing");
                    return Err(Fault::SendQueueFull);
                }
                Err(mpsc::error::TrySendError::Closed(_)) => return Err(Fault::ConnectionLost),
            }
        }
        Ok(())
    }

    /// Flush what is queued (our `Close`) within a bound, then a lingering
    /// close: FIN, then drain until the peer's FIN. Closing a socket with
    /// unread data makes the kernel send RST, which can destroy our last
    /// frames before the peer has read them. Runs detached.
    pub fn finish(self) {
        tokio::spawn(self.linger());
    }

    /// [`Wire::finish`], awaited: at most [`LINGER`] in all.
    pub async fn linger(self) {
        let Self {
            mut rd,
            tx,
            writer,
            mut buf,
            ..
        } = self;
        drop(tx);
        if let Ok(Ok(mut wr)) = tokio::time::timeout(Duration::from_millis(200), writer).await {
            let _ = wr.shutdown().await;
            let _ = tokio::time::timeout(LINGER - Duration::from_millis(200), async {
                while matches!(rd.read(&mut buf).await, Ok(n) if n > 0) {}
            })
            .await;
        }
    }

    /// The socket back, once the writer has sent what was queued (within
    /// 200 ms), to be carried to another runtime; `None` if that failed.
    pub async fn into_std(self) -> Option<std::net::TcpStream> {
        let Self { rd, tx, writer, .. } = self;
        drop(tx);
        let wr = tokio::time::timeout(Duration::from_millis(200), writer)
            .await
            .ok()?
            .ok()?;
        rd.reunite(wr).ok()?.into_std().ok()
    }
}

/// What the leader's admission learns of a handshake as it runs, and where
/// it may stop one (the per-source rate of Noise handshakes). The follower
/// passes `()`: no gate, nothing to report.
pub(super) trait Steps {
    /// Before `conn` is handed its next frame: `false` closes the
    /// connection without reading that frame. It may also tell `conn` what
    /// it needs to know for that frame ([`Connection::set_busy`]).
    fn may_continue(&mut self, _conn: &mut Connection) -> bool {
        true
    }
    /// After a frame was handled.
    fn stepped(&mut self, _conn: &Connection) {}
}

impl Steps for () {}

/// Where the first complete frame of `pending` ends; a length prefix out of
/// range ends "everything", so the connection sees and rejects it.
fn frame_end(pending: &[u8]) -> Option<usize> {
    let len = u32::from_le_bytes(pending.get(..4)?.try_into().ok()?) as usize;
    if len == 0 || len > MAX_PAYLOAD {
        return Some(pending.len());
    }
    (pending.len() >= 4 + len).then_some(4 + len)
}

/// How a handshake ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Outcome {
    /// Authorised: session frames flow.
    Authorised,
    /// Closed by the protocol (its events say why): flush the `Close`, linger.
    Closed,
    /// Cancelled by a stop or an eviction, or refused by [`Steps::may_continue`]:
    /// drop the socket without a message.
    Dropped,
}

/// Drive the handshake until the connection is authorised or closed. The
/// connection's own deadline bounds it; `cancel` (an eviction, or a stop)
/// ends it early. Frames are handed to the connection one at a time, so
/// `steps` sees every step. Needs no access to the control thread, so any
/// number can run side by side.
pub(super) async fn handshake(
    w: &mut Wire,
    conn: &mut Connection,
    epoch: Instant,
    cancel: impl Future<Output = ()>,
    steps: &mut impl Steps,
) -> Outcome {
    // Only the handshake deadline (seconds) needs the timer: a coarse tick
    // keeps a table full of idle handshakes from waking the thread 500
    // times a second each.
    let mut timer = tokio::time::interval(HANDSHAKE_TIMER);
    timer.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tokio::pin!(cancel);
    let mut pending = Vec::new();
    loop {
        if w.flush(conn).is_err() {
            conn.close(teleop_protocol::CloseCode::ProtocolViolation);
        }
        if conn.is_authorised() {
            return Outcome::Authorised;
        }
        if conn.is_closed() {
            return Outcome::Closed;
        }
        tokio::select! {
            r = w.rd.read(&mut w.buf) => match r {
                Ok(0) | Err(_) => return Outcome::Closed,
                Ok(n) => {
                    let now = now_us(epoch);
                    pending.extend_from_slice(&w.buf[..n]);
                    while let Some(end) = frame_end(&pending) {
                        if !steps.may_continue(conn) {
                            return Outcome::Dropped;
                        }
                        conn.handle_bytes(&pending[..end], now);
                        pending.drain(..end);
                        steps.stepped(conn);
                        if conn.is_authorised() {
                            // The partner's first session frames, if any.
                            conn.handle_bytes(&pending, now);
                            pending.clear();
                        }
                        if conn.is_authorised() || conn.is_closed() {
                            break;
                        }
                    }
                }
            },
            _ = timer.tick() => conn.handle_timeout(now_us(epoch)),
            () = &mut cancel => return Outcome::Dropped,
        }
    }
}
