//! `teleop netem`: a proxy that puts the link impairments of
//! [`teleop_sim::impairment`] between two real processes, over TCP, and with
//! `--udp` over UDP on the same port too (what the daemons use with
//! `link.transport = "udp"`: the handshake and control messages on TCP, the
//! states in datagrams). These hosts have no kernel netem, so this is how
//! the daemons run under delay and loss; `teleop sim` uses the same model in
//! simulated time. Each direction has its own model and seed.
//!
//! * **UDP:** each datagram meets the model as it is: lost, delayed,
//!   reordered, duplicated, or dropped by a full queue. The latest datagram
//!   on `--listen` names the client; replies from `--forward` go back to it.
//! * **TCP:** a byte stream cannot lose or reorder bytes; a chunk that the
//!   model loses (or queues out) is delivered after a retransmission
//!   timeout instead, as TCP over a lossy link would, and every chunk waits
//!   for the one before it (head-of-line blocking). Duplication and reordering
//!   do not apply.
//!
//! Delivery is scheduled on tokio's timer, which adds up to about 1 ms to
//! each delay; the proxy reports what it did per direction when it stops.

use anyhow::{Context, Result};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use teleop_sim::impairment::{Fate, Impairment, ImpairmentParams, ImpairmentStats};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::time::Instant;

/// `teleop netem` options (milliseconds and percent at this boundary).
#[derive(Debug, Clone, clap::Args)]
pub struct NetemArgs {
    /// Address to accept the client on (e.g. the follower connects here).
    #[arg(long)]
    pub listen: String,
    /// Address to forward to (e.g. the leader's link address).
    #[arg(long)]
    pub forward: String,
    /// Proxy UDP datagrams on the same port as well as TCP connections (for
    /// daemons with `link.transport = "udp"`).
    #[arg(long)]
    pub udp: bool,
    /// One-way delay (ms), 0 ..= 60000.
    #[arg(long, default_value_t = 0.0)]
    pub delay_ms: f64,
    /// Jitter, uniform in 0 ..= this (ms), 0 ..= 60000.
    #[arg(long, default_value_t = 0.0)]
    pub jitter_ms: f64,
    /// Mean loss (% of packets), 0 ..= 95.
    #[arg(long, default_value_t = 0.0)]
    pub loss_pct: f64,
    /// Mean length of a loss burst (packets; 1 is independent loss, more is Gilbert-Elliott), 1 ..= 10⁶.
    #[arg(long, default_value_t = 1.0)]
    pub burst: f64,
    /// Duplicated packets (%; UDP only), 0 ..= 100.
    #[arg(long, default_value_t = 0.0)]
    pub duplicate_pct: f64,
    /// Let jitter reorder packets (UDP only).
    #[arg(long)]
    pub reorder: bool,
    /// Bandwidth cap (kbit/s; 0 is none), 0 ..= 10⁹.
    #[arg(long, default_value_t = 0.0)]
    pub rate_kbps: f64,
    /// Longest queueing delay under the cap before a packet is dropped (ms), 0 ..= 60000.
    #[arg(long, default_value_t = 1000.0)]
    pub queue_ms: f64,
    /// TCP: extra delay of a chunk the model loses (its retransmission, ms), 0 ..= 60000.
    #[arg(long, default_value_t = 200.0)]
    pub tcp_rto_ms: f64,
    /// Impair only one direction: `forward` (listen → forward) or `backward`.
    #[arg(long, value_parser = ["forward", "backward"])]
    pub only: Option<String>,
    /// Seed of the impairment model (the backward direction uses seed + 1).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl NetemArgs {
    /// A TCP proxy from `listen` to `forward` that impairs nothing: the
    /// command line's defaults, seed 1.
    pub fn passthrough(listen: impl Into<String>, forward: impl Into<String>) -> Self {
        Self {
            listen: listen.into(),
            forward: forward.into(),
            udp: false,
            delay_ms: 0.0,
            jitter_ms: 0.0,
            loss_pct: 0.0,
            burst: 1.0,
            duplicate_pct: 0.0,
            reorder: false,
            rate_kbps: 0.0,
            queue_ms: 1000.0,
            tcp_rto_ms: 200.0,
            only: None,
            seed: 1,
        }
    }

    /// The model's parameters in SI, for one direction.
    ///
    /// # Errors
    /// A parameter out of range, named with its option.
    pub fn params(&self, direction: &str) -> Result<ImpairmentParams> {
        for (option, value, min, max) in [
            ("--delay-ms", self.delay_ms, 0.0, 60_000.0),
            ("--jitter-ms", self.jitter_ms, 0.0, 60_000.0),
            ("--loss-pct", self.loss_pct, 0.0, 95.0),
            ("--burst", self.burst, 1.0, 1e6),
            ("--duplicate-pct", self.duplicate_pct, 0.0, 100.0),
            ("--rate-kbps", self.rate_kbps, 0.0, 1e9),
            ("--queue-ms", self.queue_ms, 0.0, 60_000.0),
            ("--tcp-rto-ms", self.tcp_rto_ms, 0.0, 60_000.0),
        ] {
            if !(value.is_finite() && (min..=max).contains(&value)) {
                anyhow::bail!("{option} {value} is outside {min} ..= {max}");
            }
        }
        if self.only.as_deref().is_some_and(|o| o != direction) {
            return Ok(ImpairmentParams::NONE);
        }
        let p = ImpairmentParams {
            delay: self.delay_ms * 1e-3,
            jitter: self.jitter_ms * 1e-3,
            loss: self.loss_pct * 1e-2,
            burst: self.burst,
            duplicate: self.duplicate_pct * 1e-2,
            reorder: self.reorder,
            rate: self.rate_kbps * 1e3,
            max_queue: self.queue_ms * 1e-3,
        };
        // Each option is in range: what is left is the burst against the loss.
        p.validate()
            .with_context(|| format!("--loss-pct {} with --burst {}", self.loss_pct, self.burst))?;
        Ok(p)
    }
}

/// What each direction of a running proxy has done.
#[derive(Debug, Default, Clone, Copy, serde::Serialize)]
pub struct NetemStats {
    /// Listen → forward: the datagrams with `--udp`, else the TCP streams.
    pub forward: ImpairmentStats,
    /// Forward → listen: the datagrams with `--udp`, else the TCP streams.
    pub backward: ImpairmentStats,
    /// Listen → forward, the TCP streams (the latest connection's model).
    pub tcp_forward: ImpairmentStats,
    /// Forward → listen, the TCP streams.
    pub tcp_backward: ImpairmentStats,
}

/// A running proxy.
pub struct Netem {
    /// Where it listens.
    pub local_addr: SocketAddr,
    stats: Arc<Mutex<NetemStats>>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Netem {
    /// What the proxy has done so far.
    pub fn stats(&self) -> NetemStats {
        *lock(&self.stats)
    }

    /// Stop accepting and forwarding.
    pub fn stop(self) -> NetemStats {
        for t in &self.tasks {
            t.abort();
        }
        self.stats()
    }
}

fn lock(m: &Mutex<NetemStats>) -> std::sync::MutexGuard<'_, NetemStats> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Start the proxy on the current tokio runtime.
///
/// # Errors
/// Bad options, or the listen address cannot be bound.
pub async fn start(args: &NetemArgs) -> Result<Netem> {
    let (fwd, back) = (args.params("forward")?, args.params("backward")?);
    let target = tokio::net::lookup_host(&args.forward)
        .await
        .with_context(|| format!("--forward {}", args.forward))?
        .next()
        .with_context(|| format!("--forward {}: no address", args.forward))?;
    let stats = Arc::new(Mutex::new(NetemStats::default()));
    let epoch = Instant::now();
    let rto = Duration::from_secs_f64(args.tcp_rto_ms * 1e-3);
    let seed = args.seed;
    let listener = TcpListener::bind(&args.listen)
        .await
        .with_context(|| format!("--listen {}", args.listen))?;
    let local_addr = listener.local_addr()?;
    let mut tasks = vec![tokio::spawn(accept_tcp(
        listener,
        target,
        (fwd, back),
        rto,
        seed,
        (stats.clone(), !args.udp),
        epoch,
    ))];
    if args.udp {
        // The same port in UDP, as a daemon with `link.transport = "udp"`
        // sends its state datagrams to its TCP peer's address and port.
        let sock = UdpSocket::bind(local_addr)
            .await
            .with_context(|| format!("--listen {local_addr} (UDP)"))?;
        let bind: SocketAddr = if target.is_ipv4() {
            ([0, 0, 0, 0], 0).into()
        } else {
            ([0u16; 8], 0).into()
        };
        let upstream = UdpSocket::bind(bind)
            .await
            .context("UDP socket towards --forward")?;
        upstream
            .connect(target)
            .await
            .with_context(|| format!("--forward {target}"))?;
        let links = (
            Impairment::new(fwd, seed)?,
            Impairment::new(back, seed + 1)?,
        );
        let st = stats.clone();
        tasks.push(tokio::spawn(udp(
            Arc::new(sock),
            Arc::new(upstream),
            links,
            st,
            epoch,
        )));
    }
    Ok(Netem {
        local_addr,
        stats,
        tasks,
    })
}

/// Accept TCP connections and proxy each through a fresh pair of models.
async fn accept_tcp(
    listener: TcpListener,
    target: SocketAddr,
    (fwd, back): (ImpairmentParams, ImpairmentParams),
    rto: Duration,
    seed: u64,
    (stats, main): (Arc<Mutex<NetemStats>>, bool),
    epoch: Instant,
) {
    let mut n = 0u64;
    loop {
        let Ok((client, peer)) = listener.accept().await else {
            tokio::time::sleep(Duration::from_millis(100)).await;
            continue;
        };
        n += 1;
        let links = (
            Impairment::new(fwd, seed.wrapping_add(2 * n)),
            Impairment::new(back, seed.wrapping_add(2 * n + 1)),
        );
        let (Ok(f), Ok(b)) = links else { continue };
        let st = stats.clone();
        tokio::spawn(async move {
            match TcpStream::connect(target).await {
                Ok(server) => tcp(client, server, (f, b), rto, (st, main), epoch).await,
                Err(e) => eprintln!("netem: {peer}: cannot reach {target}: {e}"),
            }
        });
    }
}

/// `teleop netem`: run until Ctrl-C or SIGTERM, then print what was done.
///
/// # Errors
/// As [`start`].
pub async fn run(args: NetemArgs) -> Result<()> {
    let netem = start(&args).await?;
    eprintln!(
        "netem: {} -> {} ({}): {} ms + U(0, {}) ms, loss {} % (burst {}), duplicate {} %, reorder {}, rate {} kbit/s{}",
        netem.local_addr,
        args.forward,
        if args.udp { "tcp and udp" } else { "tcp" },
        args.delay_ms,
        args.jitter_ms,
        args.loss_pct,
        args.burst,
        args.duplicate_pct,
        args.reorder,
        args.rate_kbps,
        args.only.as_deref().map(|o| format!(", {o} only")).unwrap_or_default(),
    );
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
    let s = netem.stop();
    eprintln!("netem: stopped; {}", serde_json::to_string(&s)?);
    Ok(())
}

fn at(epoch: Instant, t: f64) -> Instant {
    epoch + Duration::from_secs_f64(t.max(0.0))
}

async fn udp(
    listen: Arc<UdpSocket>,
    upstream: Arc<UdpSocket>,
    links: (Impairment, Impairment),
    stats: Arc<Mutex<NetemStats>>,
    epoch: Instant,
) {
    let (mut fwd, mut back) = links;
    let client: Arc<Mutex<Option<SocketAddr>>> = Arc::default();
    let mut a = vec![0u8; 65_536];
    let mut b = vec![0u8; 65_536];
    loop {
        tokio::select! {
            r = listen.recv_from(&mut a) => {
                let Ok((n, from)) = r else { continue };
                *client.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = Some(from);
                let fate = fwd.send(epoch.elapsed().as_secs_f64(), n);
                lock(&stats).forward = fwd.stats();
                schedule(fate, epoch, a[..n].to_vec(), upstream.clone(), None);
            }
            r = upstream.recv(&mut b) => {
                let Ok(n) = r else { continue };
                let to = *client.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
                let fate = back.send(epoch.elapsed().as_secs_f64(), n);
                lock(&stats).backward = back.stats();
                if to.is_some() {
                    schedule(fate, epoch, b[..n].to_vec(), listen.clone(), to);
                }
            }
        }
    }
}

/// Send `bytes` at each arrival time of `fate` (to `to`, or on the connected socket).
fn schedule(
    fate: Fate,
    epoch: Instant,
    bytes: Vec<u8>,
    sock: Arc<UdpSocket>,
    to: Option<SocketAddr>,
) {
    let Fate::Delivered(arrivals) = fate else {
        return;
    };
    for arrival in arrivals.into_iter().flatten() {
        let (sock, bytes) = (sock.clone(), bytes.clone());
        tokio::spawn(async move {
            tokio::time::sleep_until(at(epoch, arrival)).await;
            // A datagram the kernel refuses is one more loss on this link.
            let sent = match to {
                Some(addr) => sock.send_to(&bytes, addr).await,
                None => sock.send(&bytes).await,
            };
            drop(sent);
        });
    }
}

async fn tcp(
    client: TcpStream,
    server: TcpStream,
    links: (Impairment, Impairment),
    rto: Duration,
    (stats, main): (Arc<Mutex<NetemStats>>, bool),
    epoch: Instant,
) {
    for s in [&client, &server] {
        // Small writes must not wait for Nagle on top of the emulated delay.
        drop(s.set_nodelay(true));
    }
    let (cr, cw) = client.into_split();
    let (sr, sw) = server.into_split();
    let (fwd, back) = links;
    let s1 = stats.clone();
    let a = tokio::spawn(pump(cr, sw, fwd, rto, epoch, move |st| {
        let mut s = lock(&s1);
        s.tcp_forward = st;
        if main {
            s.forward = st;
        }
    }));
    let b = tokio::spawn(pump(sr, cw, back, rto, epoch, move |st| {
        let mut s = lock(&stats);
        s.tcp_backward = st;
        if main {
            s.backward = st;
        }
    }));
    drop(tokio::join!(a, b));
}

/// One direction of a TCP connection through the model.
async fn pump(
    mut from: tokio::net::tcp::OwnedReadHalf,
    mut to: tokio::net::tcp::OwnedWriteHalf,
    mut link: Impairment,
    rto: Duration,
    epoch: Instant,
    report: impl Fn(ImpairmentStats) + Send + 'static,
) {
    let (tx, mut rx) = tokio::sync::mpsc::channel::<(Instant, Vec<u8>)>(4096);
    let writer = tokio::spawn(async move {
        while let Some((when, bytes)) = rx.recv().await {
            tokio::time::sleep_until(when).await;
            if to.write_all(&bytes).await.is_err() {
                break;
            }
        }
        drop(to.shutdown().await);
    });
    let mut last = epoch;
    let mut buf = vec![0u8; 16_384];
    loop {
        let n = match from.read(&mut buf).await {
            Ok(0) | Err(_) => break,
            Ok(n) => n,
        };
        let now = epoch.elapsed().as_secs_f64();
        let fate = link.send(now, n);
        report(link.stats());
        let p = *link.params();
        let when = match fate {
            Fate::Delivered([Some(a), _]) => at(epoch, a),
            // Lost or queued out: TCP retransmits it after its timeout.
            _ => at(epoch, now + p.delay + p.jitter) + rto,
        };
        last = last.max(when);
        // A full channel is TCP's own back-pressure: stop reading until the
        // writer catches up.
        if tx.send((last, buf[..n].to_vec())).await.is_err() {
            break;
        }
    }
    drop(tx);
    drop(writer.await);
}
