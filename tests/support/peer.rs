//! A protocol test peer: a real `Connection` over a blocking TCP socket, for
//! tests that speak to a daemon as a (possibly hostile) follower would.

use super::Keys;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};
use teleop_protocol::auth::Followers;
use teleop_protocol::keys::PrivateKey;
use teleop_protocol::message::{AuthMode, Role};
use teleop_protocol::session::{Config, Connection, Event};
use teleop_protocol::validity::Limits;

pub fn limits() -> Limits {
    Limits {
        position_min: [-3.5, -0.21, -0.21],
        position_max: [3.5, 1.78, 1.78],
        velocity_max: 5.0,
        operator_torque_max: 500.0,
        reaction_torque_max: 8000.0,
        energy_rate_max: 1e6,
        perturbation_max: 1e6,
        cartesian: Default::default(),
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
            teleop_runtime::daemon::session_parameters(&c, Role::Follower)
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
            scheme: teleop_protocol::SchemeData::default(),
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
