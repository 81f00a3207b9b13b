//! The two frames the daemon and a hardware driver exchange once per control
//! period (`HARDWARE.md` §2 has the byte layout and a C header): fixed size,
//! little-endian, no padding, a magic and a version first.

/// Magic of a sensor frame (driver → daemon): the bytes `TLS1`.
pub const SENSOR_MAGIC: [u8; 4] = *b"TLS1";
/// Magic of a command frame (daemon → driver): the bytes `TLC1`.
pub const COMMAND_MAGIC: [u8; 4] = *b"TLC1";
/// Layout version of both frames.
pub const VERSION: u16 = 1;
/// Bytes of a sensor frame without the simulator's truth block.
pub const SENSOR_BYTES: usize = 88;
/// Bytes of a sensor frame with the truth block ([`sensor_flags::TRUTH`]).
pub const SENSOR_TRUTH_BYTES: usize = 144;
/// Bytes of a command frame.
pub const COMMAND_BYTES: usize = 48;
/// Joints of either side.
pub const JOINTS: usize = 3;

/// Bits of [`SensorFrame::flags`].
pub mod sensor_flags {
    /// The drive is powered and fault-free: it may be enabled.
    pub const AMP_READY: u16 = 1 << 0;
    /// The hardware e-stop input is pressed.
    pub const ESTOP: u16 = 1 << 1;
    /// The amplifier-enable line is on now.
    pub const AMP_ENABLED: u16 = 1 << 2;
    /// The driver's watchdog dropped the enable line; it stays off until a
    /// command frame with the enable bit clear re-arms it.
    pub const WATCHDOG: u16 = 1 << 3;
    /// Bytes 88..144 hold a simulator's ground truth.
    pub const TRUTH: u16 = 1 << 4;
}

/// Bits of [`CommandFrame::flags`].
pub mod command_flags {
    /// The amplifier-enable line (a line of its own, not "zero torque").
    pub const AMP_ENABLE: u16 = 1 << 0;
    /// Teleoperation runs (information only: an indicator lamp, or the
    /// mock driver's simulated operator, who plays the script only then).
    pub const TELEOPERATING: u16 = 1 << 1;
}

/// What a simulated plant knows and real hardware does not (the report's
/// ground truth); only the mock driver sends it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameTruth {
    /// Where the simulated operator's script stands (s).
    pub script_time_s: f64,
    /// True joint angles (rad).
    pub positions: [f64; JOINTS],
    /// Leader: the hand's torque; follower: the contact torque (N·m).
    pub torque: [f64; JOINTS],
}

/// Driver → daemon, once per period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorFrame {
    /// [`sensor_flags`].
    pub flags: u16,
    /// The driver's sequence number, +1 per frame.
    pub driver_seq: u64,
    /// The driver's `CLOCK_MONOTONIC` when it sent the frame (ns).
    pub driver_time_ns: u64,
    /// `daemon_seq` of the last command frame the driver applied (0: none).
    pub echo_seq: u64,
    /// Raw encoder counts, multi-turn (the calibration makes angles).
    pub counts: [i64; JOINTS],
    /// Chamber pressures (Pa): joint 1 A, joint 1 B, joint 2 A, joint 2 B;
    /// zero on the leader.
    pub pressures: [f64; 4],
    /// Present when [`sensor_flags::TRUTH`] is set.
    pub truth: Option<FrameTruth>,
}

/// Daemon → driver, once per period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CommandFrame {
    /// [`command_flags`].
    pub flags: u16,
    /// The daemon's sequence number, +1 per frame.
    pub daemon_seq: u64,
    /// The daemon's `CLOCK_MONOTONIC` when it sent the frame (ns).
    pub daemon_time_ns: u64,
    /// Driver units after the calibration's scaling and saturation. Leader:
    /// the three motor torques; follower: base torque, valve 1, valve 2.
    pub command: [f64; JOINTS],
}

/// Why a frame was not accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Wrong length.
    #[error("{got} bytes, expected {expected}")]
    Size {
        /// Received.
        got: usize,
        /// Expected.
        expected: usize,
    },
    /// Not our magic.
    #[error("bad magic")]
    Magic,
    /// Another layout version.
    #[error("layout version {0}, expected {VERSION}")]
    Version(u16),
    /// A NaN or infinite value.
    #[error("a non-finite value")]
    NonFinite,
}

fn put(b: &mut [u8], at: usize, v: &[u8]) {
    b[at..at + v.len()].copy_from_slice(v);
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_bits(u64_at(b, at))
}

fn header(b: &[u8], magic: [u8; 4]) -> Result<u16, FrameError> {
    if b[0..4] != magic {
        return Err(FrameError::Magic);
    }
    let version = u16::from_le_bytes([b[4], b[5]]);
    if version != VERSION {
        return Err(FrameError::Version(version));
    }
    Ok(u16::from_le_bytes([b[6], b[7]]))
}

impl SensorFrame {
    /// Its bytes into `b`; returns the length used.
    pub fn encode(&self, b: &mut [u8; SENSOR_TRUTH_BYTES]) -> usize {
        let flags = match self.truth {
            Some(_) => self.flags | sensor_flags::TRUTH,
            None => self.flags & !sensor_flags::TRUTH,
        };
        put(b, 0, &SENSOR_MAGIC);
        put(b, 4, &VERSION.to_le_bytes());
        put(b, 6, &flags.to_le_bytes());
        put(b, 8, &self.driver_seq.to_le_bytes());
        put(b, 16, &self.driver_time_ns.to_le_bytes());
        put(b, 24, &self.echo_seq.to_le_bytes());
        for (j, c) in self.counts.iter().enumerate() {
            put(b, 32 + 8 * j, &c.to_le_bytes());
        }
        for (i, p) in self.pressures.iter().enumerate() {
            put(b, 56 + 8 * i, &p.to_le_bytes());
        }
        let Some(t) = self.truth else {
            return SENSOR_BYTES;
        };
        put(b, 88, &t.script_time_s.to_le_bytes());
        for j in 0..JOINTS {
            put(b, 96 + 8 * j, &t.positions[j].to_le_bytes());
            put(b, 120 + 8 * j, &t.torque[j].to_le_bytes());
        }
        SENSOR_TRUTH_BYTES
    }

    /// A frame from its bytes.
    ///
    /// # Errors
    /// [`FrameError`] naming what is wrong.
    pub fn decode(b: &[u8]) -> Result<Self, FrameError> {
        if b.len() != SENSOR_BYTES && b.len() != SENSOR_TRUTH_BYTES {
            return Err(FrameError::Size {
                got: b.len(),
                expected: SENSOR_BYTES,
            });
        }
        let flags = header(b, SENSOR_MAGIC)?;
        let expected = if flags & sensor_flags::TRUTH != 0 {
            SENSOR_TRUTH_BYTES
        } else {
            SENSOR_BYTES
        };
        if b.len() != expected {
            return Err(FrameError::Size {
                got: b.len(),
                expected,
            });
        }
        let counts = [0, 1, 2].map(|j| u64_at(b, 32 + 8 * j) as i64);
        let pressures = [0, 1, 2, 3].map(|i| f64_at(b, 56 + 8 * i));
        let truth = (expected == SENSOR_TRUTH_BYTES).then(|| FrameTruth {
            script_time_s: f64_at(b, 88),
            positions: [0, 1, 2].map(|j| f64_at(b, 96 + 8 * j)),
            torque: [0, 1, 2].map(|j| f64_at(b, 120 + 8 * j)),
        });
        let finite = pressures.iter().all(|p| p.is_finite())
            && truth.is_none_or(|t| {
                t.script_time_s.is_finite()
                    && t.positions.iter().chain(&t.torque).all(|v| v.is_finite())
            });
        if !finite {
            return Err(FrameError::NonFinite);
        }
        Ok(Self {
            flags,
            driver_seq: u64_at(b, 8),
            driver_time_ns: u64_at(b, 16),
            echo_seq: u64_at(b, 24),
            counts,
            pressures,
            truth,
        })
    }
}

impl CommandFrame {
    /// Its bytes.
    pub fn encode(&self) -> [u8; COMMAND_BYTES] {
        let mut b = [0; COMMAND_BYTES];
        put(&mut b, 0, &COMMAND_MAGIC);
        put(&mut b, 4, &VERSION.to_le_bytes());
        put(&mut b, 6, &self.flags.to_le_bytes());
        put(&mut b, 8, &self.daemon_seq.to_le_bytes());
        put(&mut b, 16, &self.daemon_time_ns.to_le_bytes());
        for (j, c) in self.command.iter().enumerate() {
            put(&mut b, 24 + 8 * j, &c.to_le_bytes());
        }
        b
    }

    /// A frame from its bytes.
    ///
    /// # Errors
    /// [`FrameError`] naming what is wrong.
    pub fn decode(b: &[u8]) -> Result<Self, FrameError> {
        if b.len() != COMMAND_BYTES {
            return Err(FrameError::Size {
                got: b.len(),
                expected: COMMAND_BYTES,
            });
        }
        let flags = header(b, COMMAND_MAGIC)?;
        let command = [0, 1, 2].map(|j| f64_at(b, 24 + 8 * j));
        if !command.iter().all(|c| c.is_finite()) {
            return Err(FrameError::NonFinite);
        }
        Ok(Self {
            flags,
            daemon_seq: u64_at(b, 8),
            daemon_time_ns: u64_at(b, 16),
            command,
        })
    }

    /// Whether the amplifier-enable line is on.
    pub fn enable(&self) -> bool {
        self.flags & command_flags::AMP_ENABLE != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_and_bad_ones_are_named() {
        let s = SensorFrame {
            flags: sensor_flags::AMP_READY,
            driver_seq: 7,
            driver_time_ns: 123,
            echo_seq: 6,
            counts: [-5, 1 << 40, 3],
            pressures: [1e6, 2e6, 3e6, 4e6],
            truth: Some(FrameTruth {
                script_time_s: 1.5,
                positions: [0.1, 0.2, 0.3],
                torque: [1.0, 2.0, 3.0],
            }),
        };
        let mut b = [0; SENSOR_TRUTH_BYTES];
        let n = s.encode(&mut b);
        assert_eq!(n, SENSOR_TRUTH_BYTES);
        let back = SensorFrame::decode(&b[..n]).unwrap();
        assert_eq!(back.truth, s.truth);
        assert_eq!((back.counts, back.echo_seq), (s.counts, 6));
        let plain = SensorFrame { truth: None, ..s };
        let n = plain.encode(&mut b);
        assert_eq!(SensorFrame::decode(&b[..n]).unwrap(), plain);
        assert_eq!(
            SensorFrame::decode(&b[..n - 1]),
            Err(FrameError::Size {
                got: 87,
                expected: 88
            })
        );
        b[4] = 2;
        assert_eq!(SensorFrame::decode(&b[..n]), Err(FrameError::Version(2)));
        let c = CommandFrame {
            flags: command_flags::AMP_ENABLE,
            daemon_seq: 9,
            daemon_time_ns: 10,
            command: [1.0, -0.5, 0.25],
        };
        let mut cb = c.encode();
        assert_eq!(CommandFrame::decode(&cb).unwrap(), c);
        cb[24..32].copy_from_slice(&f64::NAN.to_le_bytes());
        assert_eq!(CommandFrame::decode(&cb), Err(FrameError::NonFinite));
        cb[0] = b'X';
        assert_eq!(CommandFrame::decode(&cb), Err(FrameError::Magic));
    }
}
