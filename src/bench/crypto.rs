//! The cost of the link's cryptography per state frame: a `LeaderState`
//! sealed (postcard encoding, ChaCha20-Poly1305 encryption and tag) and
//! opened (tag check, decryption, decoding, sequence check) with the
//! transport keys of a real Noise IK handshake, on this thread, into
//! preallocated buffers.

use serde::Serialize;
use std::time::Instant;
use teleop_protocol::channel::Channel;
use teleop_protocol::keys::PrivateKey;
use teleop_protocol::{noise, LeaderState, Message};

/// Frames per measurement.
const FRAMES: u32 = 200_000;

/// Per-frame cost (ns of this thread's CPU time, so that other processes
/// on a shared host do not count), the median of 5 runs of `FRAMES` (200 000)
/// frames each; and the wall-clock time of the same runs.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CryptoTiming {
    /// Bytes of the sealed payload.
    pub frame_bytes: usize,
    /// Seal: encode, encrypt, tag (CPU ns per frame).
    pub seal_ns: f64,
    /// Open: verify, decrypt, decode (CPU ns per frame).
    pub open_ns: f64,
    /// Seal and open, wall-clock (ns per frame).
    pub wall_ns: f64,
}

/// This thread's CPU time (ns).
fn cpu_ns() -> f64 {
    use nix::time::{clock_gettime, ClockId};
    clock_gettime(ClockId::CLOCK_THREAD_CPUTIME_ID)
        .map_or(0.0, |t| t.tv_sec() as f64 * 1e9 + t.tv_nsec() as f64)
}

fn channels() -> anyhow::Result<(Channel, Channel)> {
    // Fixed keys: the cost does not depend on their values.
    let (l, f) = (
        PrivateKey::from_bytes([1; 32]),
        PrivateKey::from_bytes([2; 32]),
    );
    let mut i = noise::initiator(&f, &l.public(), b"bench", [3; 32])?;
    let mut r = noise::responder(&l, b"bench", [4; 32])?;
    let (mut m, mut p) = ([0u8; 128], [0u8; 128]);
    let n = i.write_message(&[], &mut m)?;
    r.read_message(&m[..n], &mut p)?;
    let n = r.write_message(&[], &mut m)?;
    i.read_message(&m[..n], &mut p)?;
    Ok((
        Channel::noise(r.into_stateless_transport_mode()?),
        Channel::noise(i.into_stateless_transport_mode()?),
    ))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Measure (about 0.5 s).
///
/// # Errors
/// If the handshake or a frame fails, which would be a bug.
pub fn measure() -> anyhow::Result<CryptoTiming> {
    let (mut leader, mut follower) = channels()?;
    let msg = Message::LeaderState(LeaderState {
        time_us: 123_456_789,
        echo_time_us: 123_456_000,
        echo_delay_us: 40,
        positions: [0.5, 0.1, -0.25],
        velocities: [0.01, -0.02, 0.03],
        operator_torque: [1.5, -0.5, 0.25],
        amplifiers: true,
        read: true,
        scheme: teleop_protocol::SchemeData::default(),
    });
    let mut frames = vec![[0u8; 512]; FRAMES as usize];
    let mut len = 0;
    let (mut seal, mut open, mut wall) = (Vec::new(), Vec::new(), Vec::new());
    let n = f64::from(FRAMES);
    for _ in 0..5 {
        let (t, c) = (Instant::now(), cpu_ns());
        for f in frames.iter_mut() {
            len = leader.seal_into(&msg, f)?;
        }
        let c1 = cpu_ns();
        seal.push((c1 - c) / n);
        for f in &frames {
            if follower.open(&f[..len]).is_err() {
                anyhow::bail!("a sealed frame did not open");
            }
        }
        open.push((cpu_ns() - c1) / n);
        wall.push(t.elapsed().as_nanos() as f64 / n);
    }
    Ok(CryptoTiming {
        frame_bytes: len,
        seal_ns: median(seal),
        open_ns: median(open),
        wall_ns: median(wall),
    })
}
