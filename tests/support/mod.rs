//! Helpers for the daemon tests: processes, HTTP, a protocol test peer, a proxy.
#![allow(dead_code)] // each test file uses a different subset

use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};
use teleop_protocol::auth::Followers;
use teleop_protocol::keys::{PrivateKey, PublicKey};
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
    /// A fresh key pair of `identity` in `NAME.key` / `NAME.key.pub`.
    pub fn key(&self, identity: &str) -> (PathBuf, PublicKey) {
        let p = self.0.join(format!("{identity}.key"));
        let public = teleop_runtime::keyfile::generate(&p, identity).unwrap();
        (p, public)
    }

    /// Key pairs of the leader and of `follower-1`.
    pub fn keys(&self) -> Keys {
        let (leader, leader_public) = self.key("leader");
        let (follower, follower_public) = self.key("follower-1");
        Keys {
            leader,
            leader_public,
            follower,
            follower_public,
        }
    }
}

/// The key files of a leader and its follower `follower-1`.
pub struct Keys {
    pub leader: PathBuf,
    pub leader_public: PublicKey,
    pub follower: PathBuf,
    pub follower_public: PublicKey,
}

impl Keys {
    /// The follower's private key.
    pub fn follower_key(&self) -> PrivateKey {
        teleop_runtime::keyfile::load(&self.follower).unwrap()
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

/// The token file beside `keys` (written on first use), holding [`token`].
pub fn token_file(keys: &Keys) -> PathBuf {
    let key = &keys.leader;
    let p = key.with_file_name("operator.token");
    if !p.exists() {
        teleop_runtime::token::write(&p, token()).unwrap();
    }
    p
}

/// A configuration for both daemons; `connect` is where the follower connects.
/// Both operator endpoints require [`token`], which [`post`] sends.
pub fn config(net: &Net, keys: &Keys, connect: u16, extra: &str) -> String {
    config_with_token(net, keys, connect, extra, Some(&token_file(keys)))
}

/// [`config`] with the given operator token file, or none.
pub fn config_with_token(
    net: &Net,
    keys: &Keys,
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
watchdog_ms = 200.0
[realtime]
max_miss_streak = 10000
max_stall_ms = 500.0
[leader_daemon]
listen = "127.0.0.1:{link}"
operator = "127.0.0.1:{lop}"
{token}
scenario = "ee-free"
private_key_file = "{lkey}"
followers = {{ "follower-1" = "{fpub}" }}
{extra}
[follower_daemon]
connect = "127.0.0.1:{connect}"
operator = "127.0.0.1:{fop}"
{token}
scenario = "ee-free"
private_key_file = "{fkey}"
leader_public_key = "{lpub}"
reconnect_min_ms = 50.0
reconnect_max_ms = 200.0
"#,
        lkey = keys.leader.display(),
        fkey = keys.follower.display(),
        lpub = keys.leader_public,
        fpub = keys.follower_public,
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

/// The leader never went green and refuses to switch on.
pub fn assert_never_on(net: &Net) {
    let s = status(net.leader_op).unwrap();
    assert_eq!(
        (s["link"].as_str(), s["amplifiers"].as_bool()),
        (Some("red"), Some(false)),
        "{s}"
    );
    let (code, body) = post(net.leader_op, "/switch-on");
    assert_eq!(code, 409, "{body}");
    assert!(body.contains("link is not up"), "{body}");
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

/// A follower played by the test: `identity` with `key`, pinning the leader of `keys`.
pub fn peer_config(keys: &Keys, key: PrivateKey, identity: &str) -> Config {
    Config {
        role: Role::Follower,
        auth: AuthMode::Keyed,
        static_key: Some(key),
        leader_key: Some(keys.leader_public),
        identity: identity.into(),
        followers: Followers::default(),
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
    /// Every byte received, as it came off the wire.
    pub wire: Vec<u8>,
    /// Answer the puzzle without reversing its bits (the leader's 4th frame
    /// is the puzzle: Hello, Noise answer, IdentityRequest, Puzzle).
    pub wrong_answer: bool,
    frames: teleop_protocol::frame::FrameDecoder,
    frames_in: usize,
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
            wire: Vec::new(),
            wrong_answer: false,
            frames: teleop_protocol::frame::FrameDecoder::new(),
            frames_in: 0,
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
                    self.wire.extend_from_slice(&buf[..n]);
                    self.frames.push(&buf[..n]);
                    while let Ok(Some(p)) = self.frames.next_payload() {
                        self.frames_in += 1;
                        if self.wrong_answer && self.frames_in == 4 {
                            // A wrong answer goes out first; the frame is
                            // still handled (so no sequence number is
                            // skipped), and the right answer it provokes
                            // comes second, after the leader has judged.
                            self.conn
                                .send_unchecked(&teleop_protocol::Message::PuzzleAnswer {
                                    answer: 12345,
                                });
                        }
                        self.conn
                            .handle_bytes(&teleop_protocol::frame::encode(&p), now);
                    }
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
/// What it does to the follower's Hello (the first frame towards the leader):
/// version 3 → 2,
pub const HELLO_VERSION: u8 = 4;
/// auth Keyed → PuzzleOnly,
pub const HELLO_AUTH: u8 = 5;
/// the same Hello in other bytes (the version as the two-byte varint `83 00`).
pub const HELLO_BYTES: u8 = 6;

/// The frames of a byte stream.
pub fn frames(bytes: &[u8]) -> Vec<Vec<u8>> {
    let mut d = teleop_protocol::frame::FrameDecoder::new();
    d.push(bytes);
    std::iter::from_fn(|| d.next_payload().ok().flatten()).collect()
}

/// A frame-aware TCP proxy between a follower and the leader.
pub struct Proxy {
    pub port: u16,
    pub mode: Arc<AtomicU8>,
    /// Every byte the followers sent towards the leader, in order.
    pub recorded: Arc<Mutex<Vec<u8>>>,
}

impl Proxy {
    pub fn start(leader_port: u16) -> Proxy {
        Self::start_with(leader_port, FORWARD)
    }

    /// A proxy in `mode` from its first connection on.
    pub fn start_with(leader_port: u16, mode: u8) -> Proxy {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let mode = Arc::new(AtomicU8::new(mode));
        let recorded = Arc::new(Mutex::new(Vec::new()));
        let (m, rec) = (mode.clone(), recorded.clone());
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
                let (m1, r1) = (m.clone(), rec.clone());
                std::thread::spawn(move || pipe(c2, s2, m1, false, Some(r1)));
                let m2 = m.clone();
                std::thread::spawn(move || pipe(server, client, m2, true, None));
            }
        });
        Proxy {
            port,
            mode,
            recorded,
        }
    }

    pub fn set(&self, mode: u8) {
        self.mode.store(mode, Ordering::SeqCst);
    }
}

/// Copy frames from `from` to `to`; `tamper` applies the proxy's mode to
/// the leader → follower stream, the Hello modes apply to the other.
fn pipe(
    mut from: TcpStream,
    mut to: TcpStream,
    mode: Arc<AtomicU8>,
    tamper: bool,
    record: Option<Arc<Mutex<Vec<u8>>>>,
) {
    let mut pending = Vec::new();
    let mut buf = [0u8; 4096];
    let mut first = true;
    loop {
        let n = match from.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => n,
        };
        if let Some(r) = &record {
            r.lock().unwrap().extend_from_slice(&buf[..n]);
        }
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
            if !tamper && first {
                // Hello{3, Follower, Keyed} = 04 00 00 00 | 00 03 01 00
                match m {
                    HELLO_VERSION => frame[5] = 2,
                    HELLO_AUTH => frame[7] = 1,
                    HELLO_BYTES => frame = vec![5, 0, 0, 0, 0, 0x83, 0x00, 1, 0],
                    _ => {}
                }
            }
            first = false;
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
