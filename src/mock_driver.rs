//! `teleop mock-driver --side leader|follower`: the reference driver of the
//! `external` backend (`HARDWARE.md`). It runs this project's simulated
//! plant, built by the same code as `backend = "sim"`
//! ([`teleop_runtime::hardware::sim_leader`] / [`sim_follower`]), behind the
//! side's `hardware.transport` (the driver's socket, or the shared-memory
//! file), and implements what `HARDWARE.md` asks of a driver: one sensor
//! frame per command frame (on the socket) or per period of its own clock,
//! the amplifier-enable line dropped when no command frame came within its
//! watchdog (and kept off until a frame with the enable bit clear re-arms
//! it), the e-stop input.
//!
//! Per command frame: apply it (enable line, commands), advance the plant
//! by the time since the previous step, read the sensors, answer. The
//! options `--mirror` and `--wrap` make the simulated hardware wrong in the
//! two ways calibration must catch.

use crate::config::SimConfig;
use anyhow::{Context, Result};
use nalgebra::Vector3;
use std::f64::consts::TAU;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use teleop_control::station::{FollowerActuation, FollowerHardware, LeaderHardware};
use teleop_runtime::hardware::calibration::DEFAULT_COUNTS_PER_REV;
use teleop_runtime::hardware::frame::{
    command_flags, sensor_flags, CommandFrame, FrameTruth, SensorFrame, COMMAND_BYTES,
    SENSOR_TRUTH_BYTES,
};
use teleop_runtime::hardware::shm::{Role, ShmLink};
use teleop_runtime::hardware::{self, advance, sim_follower};
use teleop_runtime::node::Pacer;
use teleop_sim::{HydraulicArm, LeaderDevice};

mod drivers;
pub use drivers::{kill_running, Drivers};

/// Mock driver settings.
#[derive(Debug, Clone)]
pub struct MockOptions {
    /// Which side's plant.
    pub leader: bool,
    /// Configuration (plant, scenario, `[*_daemon.hardware]`).
    pub config: SimConfig,
    /// Socket to bind (default: the side's `hardware.driver_socket`).
    pub socket: Option<PathBuf>,
    /// Drop the enable line after this long without a command frame (ms);
    /// default: the daemon's `max_stall_ms`, the lateness it tolerates itself.
    pub watchdog_ms: f64,
    /// Joints mounted mirrored: counts and actuator the other way round.
    pub mirror: Vec<usize>,
    /// Joints whose single-turn encoder wrapped at power-up (one revolution off).
    pub wrap: Vec<usize>,
    /// The e-stop input reads pressed while this file exists.
    pub estop_file: Option<PathBuf>,
    /// Encoder counts per revolution of the simulated hardware.
    pub counts_per_rev: f64,
    /// Run on its own clock at the control period (HARDWARE.md §3, "A
    /// driver on its own clock"; `lock_to`): take
    /// the newest command frame waiting, step, answer, sleep; the daemon's
    /// frame then wakes nobody. Default on the socket: answer each command
    /// frame as it comes (the lowest latency, one wake-up per tick); in
    /// shared memory (`transport = "shm"`) always paced.
    pub paced: bool,
}

impl MockOptions {
    /// Defaults for `config` and a side.
    pub fn new(config: SimConfig, leader: bool) -> Self {
        Self {
            leader,
            watchdog_ms: config.max_stall_ms(),
            config,
            socket: None,
            mirror: Vec::new(),
            wrap: Vec::new(),
            estop_file: None,
            counts_per_rev: DEFAULT_COUNTS_PER_REV,
            paced: false,
        }
    }
}

enum Plant {
    Leader(Box<LeaderDevice>),
    Follower(Box<HydraulicArm>),
}

impl Plant {
    fn apply(&mut self, enable: bool, si: [f64; 3], teleoperating: bool) {
        match self {
            Plant::Leader(d) => {
                d.set_amplifiers(enable);
                d.run_script(teleoperating);
                d.write(&Vector3::from(si));
            }
            Plant::Follower(a) => {
                a.set_amplifiers(enable);
                a.write(&FollowerActuation {
                    base_torque: si[0],
                    spool: [si[1], si[2]],
                });
            }
        }
    }

    fn step(&mut self, h: f64) {
        match self {
            Plant::Leader(d) => d.step(h),
            Plant::Follower(a) => a.step(h),
        }
    }

    /// (encoder angles, pressures, truth).
    fn read(&mut self) -> (Vector3<f64>, [f64; 4], FrameTruth) {
        match self {
            Plant::Leader(d) => {
                let q = LeaderHardware::read(d.as_mut());
                let truth = FrameTruth {
                    script_time_s: d.script_time(),
                    positions: d.position().into(),
                    torque: d.hand_torque().into(),
                };
                (q, [0.0; 4], truth)
            }
            Plant::Follower(a) => {
                let s = FollowerHardware::read(a.as_mut());
                let [[p0, p1], [p2, p3]] = s.pressures;
                let truth = FrameTruth {
                    script_time_s: 0.0,
                    positions: a.position().into(),
                    torque: a.contact_torque().into(),
                };
                (s.positions, [p0, p1, p2, p3], truth)
            }
        }
    }
}

/// Run the driver until killed.
///
/// # Errors
/// If the scenario is unknown or the socket cannot be bound.
pub fn run(opts: &MockOptions) -> Result<()> {
    let cfg = &opts.config;
    let (name, scenario) = if opts.leader {
        ("leader", &cfg.leader_daemon.scenario)
    } else {
        ("follower", &cfg.follower_daemon.scenario)
    };
    let sc = crate::demo::find_scenario(scenario)?;
    let mut plant = if opts.leader {
        Plant::Leader(Box::new(hardware::sim_leader(cfg, &sc)))
    } else {
        Plant::Follower(Box::new(sim_follower(cfg, &sc)))
    };
    let hw = hardware::hardware_config(cfg, opts.leader);
    // The real-time set-up before the socket or file exists: locking the
    // memory of this executable takes a second or more, and whoever waits
    // for it (`Drivers::start`) takes it as "answering".
    match teleop_runtime::realtime::apply(&cfg.realtime, "mock-driver") {
        Ok(a) => eprintln!("mock-driver: real-time set-up: {}", a.describe()),
        Err(e) => eprintln!("mock-driver: real-time set-up refused: {e}"),
    }
    let watchdog = Duration::from_secs_f64(opts.watchdog_ms.clamp(0.1, 60_000.0) * 1e-3);
    let mut port = if hw.transport == "shm" {
        let link = ShmLink::open(&hw.shm_file, Role::Driver)
            .with_context(|| format!("opening {}", hw.shm_file.display()))?;
        Port::Shm(link)
    } else {
        let path = opts
            .socket
            .clone()
            .unwrap_or_else(|| hw.driver_socket.clone());
        // A socket file a live driver is bound to accepts a connection; a
        // stale one (left by a driver that was killed) refuses it and is
        // replaced.
        if UnixDatagram::unbound().is_ok_and(|probe| probe.connect(&path).is_ok()) {
            anyhow::bail!(
                "{} is in use by a running driver (another teleop mock-driver, or the hardware's): stop it, or give this one --socket",
                path.display()
            );
        }
        let _ = std::fs::remove_file(&path);
        let socket =
            UnixDatagram::bind(&path).with_context(|| format!("binding {}", path.display()))?;
        socket.set_read_timeout(Some(watchdog))?;
        // On its own clock it never waits in `recv`.
        socket.set_nonblocking(opts.paced)?;
        Port::Socket(socket, None, path)
    };
    let paced = opts.paced || matches!(port, Port::Shm(_));
    let sign = |j: usize| if opts.mirror.contains(&j) { -1.0 } else { 1.0 };
    let cpr = opts.counts_per_rev;
    let wrap = |j: usize| {
        if opts.wrap.contains(&j) {
            cpr as i64
        } else {
            0
        }
    };
    eprintln!(
        "mock-driver: {name} plant ({scenario}) on {}, watchdog {:.1} ms",
        port.describe(),
        watchdog.as_secs_f64() * 1e3
    );
    let period = cfg.period();
    if paced {
        eprintln!(
            "mock-driver: paced by its own {:.1} ms clock (not by the daemon's frames)",
            period * 1e3
        );
    }
    let mut buf = [0u8; COMMAND_BYTES + 1];
    let mut out = [0u8; SENSOR_TRUTH_BYTES];
    let mut line = Line::default();
    let mut stale = Stale::default();
    let mut seq = 0u64;
    let mut last_step = Instant::now();
    let mut pacer = Pacer::new(Duration::from_secs_f64(period));
    let period_ns = (period * 1e9).round() as i64;
    loop {
        let estop = opts.estop_file.as_ref().is_some_and(|p| p.exists());
        // The daemon's send time of a frame applied (its `daemon_time_ns`).
        // A frame older than the watchdog (sent before this driver was
        // stopped or descheduled that long, by a daemon that may be gone
        // since) is stale: dropped, as a bad frame is (HARDWARE.md §3).
        let mut command = |line: &mut Line, frame: &[u8]| match CommandFrame::decode(frame) {
            Ok(c) if age(&c) > watchdog => {
                stale.drop(age(&c), watchdog);
                None
            }
            Ok(c) => {
                stale.end();
                line.command(&c, estop, &sign, &mut plant);
                Some(c.daemon_time_ns)
            }
            Err(e) => {
                eprintln!("mock-driver: command frame refused: {e}");
                None
            }
        };
        let silent = if paced {
            pacer.wait();
            let mut sent = None;
            while let Some(n) = port.take(&mut buf) {
                let frame = buf.get(..n).unwrap_or(&[]);
                sent = command(&mut line, frame).or(sent);
            }
            if let Some(sent) = sent {
                lock_to(&mut pacer, period_ns, sent);
            }
            sent.is_none() && line.last_command.elapsed() > watchdog
        } else {
            // Wait no longer than the watchdog has left: a wake-up without a
            // frame (below) starts the wait again, not the watchdog.
            let left = watchdog.saturating_sub(line.last_command.elapsed());
            port.wait_at_most(left.max(Duration::from_millis(1)));
            match port.take(&mut buf) {
                // A frame dropped as stale or bad is no command: the
                // watchdog runs on through a stream of them.
                Some(n) => {
                    command(&mut line, &buf[..n]);
                    line.last_command.elapsed() > watchdog
                }
                // Woken within the watchdog without a frame: a process
                // stopped and continued (or descheduled) has its `recv`
                // fail with EINTR (signal(7)), which is not the daemon's
                // silence. Wait again.
                None if line.last_command.elapsed() <= watchdog => continue,
                None => true,
            }
        };
        if silent {
            line.silent(watchdog, &mut plant);
        }
        if estop && line.enabled {
            line.enabled = false;
            plant.apply(false, [0.0; 3], false);
        }
        let now = Instant::now();
        advance((now - last_step).as_secs_f64(), period, |h| plant.step(h));
        last_step = now;
        let (q, pressures, truth) = plant.read();
        let mut flags = 0;
        if !estop {
            flags |= sensor_flags::AMP_READY;
        }
        if estop {
            flags |= sensor_flags::ESTOP;
        }
        if line.enabled {
            flags |= sensor_flags::AMP_ENABLED;
        }
        if line.tripped {
            flags |= sensor_flags::WATCHDOG;
        }
        seq += 1;
        let frame = SensorFrame {
            flags,
            driver_seq: seq,
            driver_time_ns: teleop_runtime::clock::monotonic_ns().unwrap_or(0) as u64,
            echo_seq: line.echo,
            counts: [0, 1, 2].map(|j| (sign(j) * q[j] * cpr / TAU).round() as i64 + wrap(j)),
            pressures,
            truth: Some(truth),
        };
        let n = frame.encode(&mut out);
        port.answer(&out[..n]);
    }
}

/// The driver's end of the transport.
enum Port {
    /// Its bound socket, the address the daemon's frames come from (answers
    /// go there), and its path.
    Socket(UnixDatagram, Option<SocketAddr>, PathBuf),
    /// The driver's end of the shared-memory file.
    Shm(ShmLink),
}

impl Port {
    fn describe(&self) -> String {
        match self {
            Port::Socket(_, _, path) => path.display().to_string(),
            Port::Shm(link) => format!("shared memory {}", link.path().display()),
        }
    }

    /// Let the next [`take`](Self::take) on a blocking socket wait at most
    /// `d` (nothing in shared memory, which never waits).
    fn wait_at_most(&self, d: Duration) {
        if let Port::Socket(socket, ..) = self {
            // A timeout the socket refuses leaves the previous one, the
            // watchdog: late by at most that.
            let _kept = socket.set_read_timeout(Some(d));
        }
    }

    /// The next command frame into `buf` (its length): on a blocking
    /// socket the next within the watchdog, on a non-blocking one the next
    /// waiting, in shared memory the newest if it is new.
    fn take(&mut self, buf: &mut [u8]) -> Option<usize> {
        let n = match self {
            Port::Socket(socket, peer, _) => {
                let (n, from) = socket.recv_from(buf).ok()?;
                *peer = Some(from);
                n
            }
            Port::Shm(link) => link.take(buf)?,
        };
        Some(n)
    }

    fn answer(&mut self, frame: &[u8]) {
        match self {
            Port::Socket(socket, Some(peer), _) => {
                // A daemon that is gone is the watchdog's business.
                let _gone = socket.send_to_addr(frame, peer);
            }
            Port::Socket(_, None, _) => {}
            Port::Shm(link) => link.publish(frame),
        }
    }
}

/// How long ago the daemon sent `c` (its `daemon_time_ns` on this host's
/// `CLOCK_MONOTONIC`); zero for a send time in the future.
fn age(c: &CommandFrame) -> Duration {
    let now = teleop_runtime::clock::monotonic_ns().map_or(0, |n| u64::try_from(n).unwrap_or(0));
    Duration::from_nanos(now.saturating_sub(c.daemon_time_ns))
}

/// Half a period after the daemon's sends: the shift of a paced driver's
/// clock (HARDWARE.md §3, "A driver on its own clock"), as a fieldbus
/// master's sync shift is; the daemon's tick then finds an answer half a
/// period old. At a phase of its own the two clocks can sit within their
/// jitter of each other, and the daemon's ticks alternate between answers
/// of one and of two periods before (11.7 % of the ticks found nothing new
/// in one run of `teleop bench --backend external` before the lock). Each
/// frame moves the clock an eighth of the way; a send time more than a
/// second off is not this host's `CLOCK_MONOTONIC` and is ignored.
fn lock_to(pacer: &mut Pacer, period_ns: i64, sent_ns: u64) {
    let Ok(sent) = i64::try_from(sent_ns) else {
        return;
    };
    let next = pacer.deadline_ns();
    if (next - sent).abs() > 1_000_000_000 {
        return;
    }
    let mut e = (next - sent - period_ns / 2).rem_euclid(period_ns);
    if e > period_ns / 2 {
        e -= period_ns;
    }
    pacer.shift(-e / 8);
}

/// A streak of stale command frames dropped: the first is reported at
/// once, the rest when the streak ends (a driver that was descheduled
/// finds one per period of its absence waiting, and a line for each would
/// slow its catching up).
#[derive(Default)]
struct Stale {
    /// Frames dropped in this streak.
    dropped: u32,
    /// The oldest of them.
    oldest: Duration,
}

impl Stale {
    fn drop(&mut self, age: Duration, watchdog: Duration) {
        if self.dropped == 0 {
            eprintln!(
                "mock-driver: command frame {:.1} ms old (watchdog {:.1} ms): dropped",
                age.as_secs_f64() * 1e3,
                watchdog.as_secs_f64() * 1e3
            );
        }
        self.dropped += 1;
        self.oldest = self.oldest.max(age);
    }

    fn end(&mut self) {
        if self.dropped > 1 {
            eprintln!(
                "mock-driver: {} stale command frames dropped in all, the oldest {:.1} ms old",
                self.dropped,
                self.oldest.as_secs_f64() * 1e3
            );
        }
        *self = Self::default();
    }
}

/// The driver's side of the amplifier-enable line and who commands it.
struct Line {
    /// The enable line.
    enabled: bool,
    /// The watchdog dropped the line, or the driver has just started; a
    /// frame with enable off re-arms it. Starting tripped means a driver
    /// restarted under a daemon that still commands enable does not switch
    /// the amplifiers on by itself (HARDWARE.md §3).
    tripped: bool,
    /// The daemon's sequence number of the newest command frame.
    echo: u64,
    /// When that frame came.
    last_command: Instant,
}

impl Default for Line {
    fn default() -> Self {
        Self {
            enabled: false,
            tripped: true,
            echo: 0,
            last_command: Instant::now(),
        }
    }
}

impl Line {
    /// A command frame from `from`: apply it (HARDWARE.md §3).
    fn command(
        &mut self,
        c: &CommandFrame,
        estop: bool,
        sign: &impl Fn(usize) -> f64,
        plant: &mut Plant,
    ) {
        self.last_command = Instant::now();
        self.echo = c.daemon_seq;
        if self.tripped && !c.enable() {
            self.tripped = false;
            eprintln!("mock-driver: re-armed by a command with enable off");
        }
        self.enabled = c.enable() && !self.tripped && !estop;
        let si = [0, 1, 2].map(|j| sign(j) * c.command[j]);
        let teleop = c.flags & command_flags::TELEOPERATING != 0;
        plant.apply(
            self.enabled,
            if self.enabled { si } else { [0.0; 3] },
            teleop,
        );
    }

    /// No command frame within the watchdog: the line drops, and stays down.
    fn silent(&mut self, watchdog: Duration, plant: &mut Plant) {
        if self.enabled {
            let silent = self.last_command.elapsed().as_secs_f64() * 1e3;
            eprintln!(
                "mock-driver: no command frame for {silent:.1} ms (watchdog {:.1} ms): amplifier-enable dropped",
                watchdog.as_secs_f64() * 1e3
            );
            self.tripped = true;
        }
        self.enabled = false;
        plant.apply(false, [0.0; 3], false);
    }
}
