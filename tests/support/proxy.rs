//! A TCP proxy between follower and leader that can stall, replay, corrupt or
//! rewrite the leader → follower stream on command.

use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex};

/// What the proxy does to the leader → follower stream.
pub const FORWARD: u8 = 0;
pub const STALL: u8 = 1;
pub const REPLAY_ONE: u8 = 2;
pub const CORRUPT_ONE: u8 = 3;
/// What it does to the follower's Hello (the first frame towards the leader):
/// version → 2,
pub const HELLO_VERSION: u8 = 4;
/// auth Keyed → PuzzleOnly,
pub const HELLO_AUTH: u8 = 5;
/// the same Hello in other bytes (the version as a two-byte varint, `84 00` for 4).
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
                    HELLO_BYTES => {
                        let v = 0x80 | teleop_protocol::PROTOCOL_VERSION as u8;
                        frame = vec![5, 0, 0, 0, 0, v, 0x00, 1, 0];
                    }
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
