//! The UDP side of a session with `link.transport = "udp"` (`PROTOCOL.md`
//! §9): the state frames as datagrams, beside the TCP connection that
//! carried the handshake and carries the control messages.
//!
//! The leader's socket is bound on its link address (the TCP port, in UDP)
//! for the daemon's lifetime and serves whichever session is live; it
//! learns where the follower sends from out of the first datagram that
//! verifies, and follows it to a new address only on another one that
//! verifies (as WireGuard roams). The follower opens a socket per
//! connection, connected to the leader's address, so the kernel drops
//! datagrams from anyone else.

use std::net::SocketAddr;
use std::sync::Arc;
use teleop_protocol::frame::MAX_PAYLOAD;
use teleop_protocol::session::Connection;
use tokio::net::UdpSocket;
use tracing::warn;

/// Kernel buffers of a datagram socket (bytes; Linux doubles them): about
/// 0.1 s of state datagrams at 1 kHz, as for the TCP send buffer.
const SOCKET_BUFFER: usize = 32 * 1024;

/// Bind the leader's datagram socket on its link address.
///
/// # Errors
/// If the UDP port is taken or cannot be bound.
pub fn bind(addr: SocketAddr) -> std::io::Result<std::net::UdpSocket> {
    let s = std::net::UdpSocket::bind(addr)?;
    s.set_nonblocking(true)?;
    size_buffers(&s);
    Ok(s)
}

fn size_buffers(s: &std::net::UdpSocket) {
    let r = socket2::SockRef::from(s);
    if let Err(e) = r
        .set_send_buffer_size(SOCKET_BUFFER)
        .and_then(|()| r.set_recv_buffer_size(SOCKET_BUFFER))
    {
        warn!(event = "link", error = %e, "datagram socket buffer sizes not set");
    }
}

/// One session's datagram path.
pub(super) struct Udp {
    sock: Arc<UdpSocket>,
    /// Where datagrams go: the leader, for the follower (the socket is
    /// connected to it); the follower's latest verified address, for the leader.
    peer: Option<SocketAddr>,
    connected: bool,
    buf: Box<[u8; MAX_PAYLOAD + 1]>,
    /// Datagrams the kernel refused to send (a full buffer, an ICMP error).
    unsent: u64,
}

impl Udp {
    /// The follower's path towards the leader at `leader` (its TCP peer address).
    ///
    /// # Errors
    /// If a socket cannot be opened or connected.
    pub fn follower(leader: SocketAddr) -> std::io::Result<Self> {
        let any: SocketAddr = if leader.is_ipv4() {
            ([0, 0, 0, 0], 0).into()
        } else {
            ([0u16; 8], 0).into()
        };
        let s = std::net::UdpSocket::bind(any)?;
        s.connect(leader)?;
        s.set_nonblocking(true)?;
        size_buffers(&s);
        Ok(Self::new(
            Arc::new(UdpSocket::from_std(s)?),
            Some(leader),
            true,
        ))
    }

    /// The leader's path, on its daemon-long socket; the peer is learnt.
    pub fn leader(sock: Arc<UdpSocket>) -> Self {
        Self::new(sock, None, false)
    }

    fn new(sock: Arc<UdpSocket>, peer: Option<SocketAddr>, connected: bool) -> Self {
        Self {
            sock,
            peer,
            connected,
            buf: Box::new([0u8; MAX_PAYLOAD + 1]),
            unsent: 0,
        }
    }

    /// Wait for the next datagram; never ready without a path. An error
    /// (an ICMP port-unreachable reported on the follower's connected
    /// socket) yields `None`: the partner's silence is the watchdog's.
    pub async fn recv(udp: &mut Option<Udp>) -> Option<(usize, SocketAddr)> {
        match udp {
            Some(u) => u.sock.recv_from(&mut u.buf[..]).await.ok(),
            None => std::future::pending().await,
        }
    }

    /// Hand the datagram just received (`n` bytes from `from`) to `conn`.
    /// One longer than a frame's payload is handed over whole-size so the
    /// connection rejects it. A datagram that `conn` accepts names the
    /// follower's address (leader side).
    pub fn deliver(&mut self, conn: &mut Connection, n: usize, from: SocketAddr, now_us: u64) {
        let before = conn.counters().received;
        conn.handle_datagram(&self.buf[..n.min(self.buf.len())], now_us);
        if !self.connected && conn.counters().received > before && self.peer != Some(from) {
            self.peer = Some(from);
        }
    }

    /// Send what `conn` sealed as datagrams. A datagram the kernel does not
    /// take is lost, as the network may lose it; the first such failure of
    /// a session is logged. The leader drops its states until the
    /// follower's first datagram has told it where to send them.
    pub fn flush(&mut self, conn: &mut Connection) {
        while let Some(d) = conn.poll_datagram() {
            let sent = match (self.connected, self.peer) {
                (true, _) => self.sock.try_send(&d),
                (false, Some(to)) => self.sock.try_send_to(&d, to),
                (false, None) => continue,
            };
            if let Err(e) = sent {
                if self.unsent == 0 {
                    warn!(event = "link", error = %e, "a state datagram was not sent (counted as lost; the partner's watchdog covers a lasting failure)");
                }
                self.unsent += 1;
            }
        }
    }

    /// Datagrams the kernel refused this session.
    pub fn unsent(&self) -> u64 {
        self.unsent
    }
}
