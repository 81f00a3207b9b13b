//! Helpers for the daemon tests: processes, HTTP, a protocol test peer, a proxy.
#![allow(dead_code)] // each test file uses a different subset

use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};
use teleop_protocol::message::{AuthMode, Role};
use teleop_protocol::session::{Config, Connection, Event};
use teleop_protocol::validity::Limits;
use teleop_runtime::token::OperatorToken;

/// Daemon tests run one at a time: each starts 1 kHz control loops, and a
/// 2-core host shared by several would make their timing meaningless.
pub static SERIAL: Mutex<()> = Mutex::new(());

pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

pub struct Dir(pub PathBuf);

impl Dir {
    pub fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!("teleop-it-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Dir(p)
    }
    pub fn key(&self, name: &str) -> PathBuf {
        let p = self.0.join(name);
        teleop_runtime::keyfile::generate(&p).unwrap();
        p
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Ports and key of one leader/follower pair.
pub struct Net {
    pub link: u16,
    pub leader_op: u16,
    pub follower_op: u16,
}

impl Net {
    pub fn new() -> Self {
        Net {
            link: free_port(),
            leader_op: free_port(),
            follower_op: free_port(),
        }
    }
}

/// The operator token of every daemon these tests start (one per test process).
pub fn token() -> &'static OperatorToken {
    static TOKEN: OnceLock<OperatorToken> = OnceLock::new();
    TOKEN.get_or_init(OperatorToken::random)
}

/// The token file beside `key` (written on first use), holding [`token`].
pub fn token_file(key: &std::path::Path) -> PathBuf {
    let p = key.with_file_name("operator.token");
    if !p.exists() {
        teleop_runtime::token::write(&p, token()).unwrap();
    }
    p
}

/// A configuration for both daemons; `connect` is where the follower connects.
/// Both operator endpoints require [`token`], which [`post`] sends.
pub fn config(net: &Net, key: &std::path::Path, connect: u16, extra: &str) -> String {
    config_with_token(net, key, connect, extra, Some(&token_file(key)))
}

/// [`config`] with the given operator token file, or none.
pub fn config_with_token(
    net: &Net,
    key: &std::path::Path,
    connect: u16,
    extra: &str,
    token_file: Option<&std::path::Path>,
) -> String {
    let token = token_file.map_or(String::new(), |p| {
        format!("operator_token_file = \"{}\"", p.display())
    });
    format!(
        r#"
[link]
auth = "keyed"
key_file = "{key}"
watchdog_ms = 200.0
[realtime]
max_miss_streak = 10000
max_stall_ms = 500.0
[leader_daemon]
listen = "127.0.0.1:{link}"
operator = "127.0.0.1:{lop}"
{token}
scenario = "ee-free"
{extra}
[follower_daemon]
connect = "127.0.0.1:{connect}"
operator = "127.0.0.1:{fop}"
{token}
scenario = "ee-free"
reconnect_min_ms = 50.0
reconnect_max_ms = 200.0
"#,
        key = key.display(),
        link = net.link,
        lop = net.leader_op,
        fop = net.follower_op,
    )
}

pub struct Proc {
    pub child: Child,
    pub log: PathBuf,
}

impl Proc {
    pub fn spawn(bin: &str, dir: &Dir, name: &str, cfg: &str) -> Proc {
        let cfg_path = dir.0.join(format!("{name}.toml"));
        std::fs::write(&cfg_path, cfg).unwrap();
        let log = dir.0.join(format!("{name}.log"));
        let child = Command::new(bin)
            .arg("--config")
            .arg(&cfg_path)
            .arg("--log-format")
            .arg("json")
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .expect("spawn daemon");
        Proc { child, log }
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    pub fn kill9(&mut self) {
        let _ = Command::new("kill")
            .arg("-9")
            .arg(self.child.id().to_string())
            .status();
        let _ = self.child.wait();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One HTTP/1.1 request on loopback with the test [`token`]; returns (status code, body).
pub fn http(port: u16, method: &str, path: &str) -> Option<(u16, String)> {
    let auth = format!("Bearer {}", token().as_str());
    http_auth(port, method, path, Some(&auth))
}

/// One HTTP/1.1 request on loopback with `authorization` as the
/// `Authorization` header's value, or no such header; returns (status code, body).
pub fn http_auth(
    port: u16,
    method: &str,
    path: &str,
    authorization: Option<&str>,
) -> Option<(u16, String)> {
    let mut s = TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    let auth = authorization.map_or(String::new(), |a| format!("Authorization: {a}\r\n"));
    write!(s, "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n{auth}Content-Length: 0\r\nConnection: close\r\n\r\n").ok()?;
    let mut text = String::new();
    s.read_to_string(&mut text).ok()?;
    let code = text.split_whitespace().nth(1)?.parse().ok()?;
    let body = text.split("\r\n\r\n").nth(1).unwrap_or("").to_string();
    Some((code, body))
}

pub fn status(port: u16) -> Option<serde_json::Value> {
    http(port, "GET", "/status").and_then(|(_, b)| serde_json::from_str(&b).ok())
}

/// Poll `/status` until `pred` holds; returns the time it took.
pub fn wait_status(
    port: u16,
    secs: f64,
    pred: impl Fn(&serde_json::Value) -> bool,
) -> Option<Duration> {
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < secs {
        if let Some(s) = status(port) {
            if pred(&s) {
                return Some(start.elapsed());
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    None
}

pub fn post(port: u16, path: &str) -> (u16, String) {
    http(port, "POST", path).unwrap_or((0, String::new()))
}

/// The operator procedure of 000 §4.1 on both daemons; panics with the refusal if any.
pub fn start_teleoperation(net: &Net) {
    assert!(
        wait_status(net.leader_op, 10.0, |s| s["link"] == "green").is_some(),
        "leader link never green"
    );
    assert!(
        wait_status(net.follower_op, 10.0, |s| s["link"] == "green").is_some(),
        "follower link never green"
    );
    assert_eq!(post(net.leader_op, "/switch-on").0, 200);
    assert_eq!(post(net.follower_op, "/switch-on").0, 200);
    assert_eq!(post(net.leader_op, "/read").0, 200);
    let mut last = (0, String::new());
    for _ in 0..100 {
        last = post(net.follower_op, "/read");
        if last.0 == 200 {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(last.0, 200, "follower Read refused: {}", last.1);
    assert!(wait_status(net.leader_op, 5.0, |s| s["teleoperating"] == true).is_some());
    assert!(wait_status(net.follower_op, 5.0, |s| s["teleoperating"] == true).is_some());
}

pub fn limits() -> Limits {
    Limits {
        position_min: [-3.5, -0.21, -0.21],
        position_max: [3.5, 1.78, 1.78],
        velocity_max: 5.0,
        operator_torque_max: 500.0,
        reaction_torque_max: 8000.0,
        perturbation_max: 1e6,
    }
}

pub fn peer_config(key: Option<[u8; 32]>, identity: &str) -> Config {
    Config {
        role: Role::Follower,
        auth: AuthMode::Keyed,
        key,
        identity: identity.into(),
        allowed_identities: vec![],
        watchdog_us: 5_000_000,
        handshake_timeout_us: 5_000_000,
        max_rejected_streak: 3,
        max_invalid_streak: 3,
        limits: limits(),
        parameters: {
            // what the daemons of `config()` share
            let mut c = teleop_runtime::config::SimConfig::default();
            c.link.watchdog_ms = Some(200.0);
            teleop_runtime::daemon::session_parameters(&c)
        },
    }
}

/// A follower played by the test over a blocking socket.
pub struct Peer {
    pub stream: TcpStream,
    pub conn: Connection,
    epoch: Instant,
    /// Sent every pump cycle once authorised, as a real follower streams its state.
    pub heartbeat: Option<teleop_protocol::FollowerState>,
}

impl Peer {
    pub fn connect(port: u16, cfg: Config) -> Peer {
        Self::on(TcpStream::connect(("127.0.0.1", port)).unwrap(), cfg)
    }

    /// Connect with a tiny receive buffer, as a peer that will stop reading.
    pub fn connect_small_buffer(port: u16, cfg: Config) -> Peer {
        let s = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None).unwrap();
        s.set_recv_buffer_size(2048).unwrap();
        let addr: std::net::SocketAddr = ([127, 0, 0, 1], port).into();
        s.connect(&addr.into()).unwrap();
        Self::on(s.into(), cfg)
    }

    fn on(stream: TcpStream, cfg: Config) -> Peer {
        stream
            .set_read_timeout(Some(Duration::from_millis(2)))
            .unwrap();
        let epoch = Instant::now();
        let conn = Connection::client(cfg, rand::random(), 0);
        let heartbeat = Some(teleop_protocol::FollowerState {
            time_us: 0,
            echo_delay_us: 0,
            echo_time_us: 0,
            positions: [0.0, std::f64::consts::FRAC_PI_6, 0.0],
            perturbation: [0.0; 3],
            reaction_torque: [0.0; 3],
            amplifiers: false,
            read: false,
        });
        Peer {
            stream,
            conn,
            epoch,
            heartbeat,
        }
    }

    fn now(&self) -> u64 {
        self.epoch.elapsed().as_micros() as u64
    }

    /// Keep sending heartbeats every millisecond for `secs` without reading a
    /// byte; returns when a write fails (the leader closed) or the time is up.
    pub fn send_only(&mut self, secs: f64) {
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < secs {
            if let Some(h) = self.heartbeat {
                // refused only outside a session, which the test then sees
                let _refused_outside_a_session =
                    self.conn.send(&teleop_protocol::Message::FollowerState(h));
            }
            while let Some(b) = self.conn.poll_transmit() {
                if self.stream.write_all(&b).is_err() {
                    return;
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Exchange bytes for `secs` or until the connection closes; returns the events.
    pub fn pump(&mut self, secs: f64) -> Vec<Event> {
        let mut events = Vec::new();
        let start = Instant::now();
        let mut buf = [0u8; 4096];
        while start.elapsed().as_secs_f64() < secs {
            if let (true, Some(h)) = (self.conn.is_authorised(), self.heartbeat) {
                // refused only outside a session, which the test then sees
                let _refused_outside_a_session =
                    self.conn.send(&teleop_protocol::Message::FollowerState(h));
            }
            while let Some(b) = self.conn.poll_transmit() {
                let _ = self.stream.write_all(&b);
            }
            match self.stream.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => {
                    let now = self.now();
                    self.conn.handle_bytes(&buf[..n], now);
                }
                Err(e)
                    if e.kind() == std::io::ErrorKind::WouldBlock
                        || e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(_) => break,
            }
            let now = self.now();
            self.conn.handle_timeout(now);
            events.extend(std::iter::from_fn(|| self.conn.poll_event()));
            if self.conn.is_closed() {
                while let Some(b) = self.conn.poll_transmit() {
                    let _ = self.stream.write_all(&b);
                }
                break;
            }
        }
        events
    }
}

pub fn closed(events: &[Event]) -> Option<teleop_protocol::CloseCode> {
    events.iter().find_map(|e| match e {
        Event::Closed { code, .. } => Some(*code),
        _ => None,
    })
}

/// What the proxy does to the leader → follower stream.
pub const FORWARD: u8 = 0;
pub const STALL: u8 = 1;
pub const REPLAY_ONE: u8 = 2;
pub const CORRUPT_ONE: u8 = 3;

/// A frame-aware TCP proxy between a follower and the leader.
pub struct Proxy {
    pub port: u16,
    pub mode: Arc<AtomicU8>,
}

impl Proxy {
    pub fn start(leader_port: u16) -> Proxy {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let mode = Arc::new(AtomicU8::new(FORWARD));
        let m = mode.clone();
        std::thread::spawn(move || {
            for client in listener.incoming() {
                let Ok(client) = client else { return };
                // The leader may not listen yet: drop this client, the follower retries.
                let Ok(server) = TcpStream::connect(("127.0.0.1", leader_port)) else {
                    continue;
                };
                let _ = client.set_nodelay(true);
                let _ = server.set_nodelay(true);
                let (c2, s2) = (client.try_clone().unwrap(), server.try_clone().unwrap());
                let m1 = m.clone();
                std::thread::spawn(move || pipe(c2, s2, m1, false));
                let m2 = m.clone();
                std::thread::spawn(move || pipe(server, client, m2, true));
            }
        });
        Proxy { port, mode }
    }

    pub fn set(&self, mode: u8) {
        self.mode.store(mode, Ordering::SeqCst);
    }
}

/// Copy frames from `from` to `to`; `tamper` applies the proxy's mode.
fn pipe(mut from: TcpStream, mut to: TcpStream, mode: Arc<AtomicU8>, tamper: bool) {
    let mut pending = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let n = match from.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => n,
        };
        pending.extend_from_slice(&buf[..n]);
        while pending.len() >= 4 {
            let len = u32::from_le_bytes([pending[0], pending[1], pending[2], pending[3]]) as usize;
            if pending.len() < 4 + len {
                break;
            }
            let mut frame: Vec<u8> = pending.drain(..4 + len).collect();
            let m = mode.load(Ordering::SeqCst);
            if m == STALL {
                continue; // swallow: the peer sees silence on an open connection
            }
            if tamper && m == CORRUPT_ONE {
                let last = frame.len() - 1;
                frame[last] ^= 0x01;
                mode.store(FORWARD, Ordering::SeqCst);
            }
            if to.write_all(&frame).is_err() {
                return;
            }
            if tamper && m == REPLAY_ONE {
                let _ = to.write_all(&frame);
                mode.store(FORWARD, Ordering::SeqCst);
            }
        }
    }
    let _ = to.shutdown(Shutdown::Both);
}
