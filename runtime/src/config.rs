//! Configuration of `teleop sim`: TOML into typed structs.
//!
//! Every section and key is optional and defaults to the values in
//! `configs/sim.toml`, which documents each key with its unit and range.
//! Angles are given in degrees (keys end in `_deg`), everything else in SI;
//! the conversion to radians happens once, here. Unknown keys are rejected
//! (`deny_unknown_fields`), and [`SimConfig::validate`] rejects out-of-range
//! values with the file, the key, the value and the allowed range.

use serde::{Deserialize, Serialize};
use std::path::Path;
use teleop_control::impedance::ImpedanceFeedforward;
use teleop_sim::{HydraulicArmParams, LeaderDeviceParams};

mod safety;
pub use safety::FollowerSafetyConfig;

/// A configuration error, naming the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Read {
        /// File path.
        file: String,
        /// Cause.
        source: std::io::Error,
    },
    /// TOML syntax error, unknown key or wrong type.
    #[error("{file}: {message}")]
    Parse {
        /// File path.
        file: String,
        /// The parser's message (names the key and its line).
        message: String,
    },
    /// A value outside its allowed range.
    #[error("{file}: `{key}` = {value} is out of range; allowed {min} ..= {max}")]
    OutOfRange {
        /// File path.
        file: String,
        /// Dotted key, with index for arrays.
        key: String,
        /// Offending value.
        value: f64,
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// A value that is in range but unusable with the rest (e.g. unstable gains).
    #[error("{file}: `{key}`: {message}")]
    Invalid {
        /// File path.
        file: String,
        /// Dotted key.
        key: String,
        /// Why.
        message: String,
    },
}

/// Whole simulator configuration.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Timing and seed.
    pub run: RunConfig,
    /// Follower (TSMCSPO) controller.
    pub follower: FollowerConfig,
    /// Leader (impedance) controller.
    pub leader: LeaderConfig,
    /// How far the true plants are from the controllers' nominal models.
    pub mismatch: MismatchConfig,
    /// True hydraulic arm.
    pub plant: HydraulicArmParams,
    /// True leader device.
    pub leader_device: LeaderDeviceParams,
    /// Operator's hand.
    pub operator: OperatorConfig,
    /// Wall used by the contact scenarios.
    pub environment: EnvironmentConfig,
    /// Link between the daemons (both sides must agree).
    pub link: LinkConfig,
    /// The leader daemon.
    pub leader_daemon: LeaderDaemonConfig,
    /// The follower daemon.
    pub follower_daemon: FollowerDaemonConfig,
    /// The daemons' control loops.
    pub realtime: RealtimeConfig,
}

/// Authentication mode of the link (see `protocol/PROTOCOL.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum AuthConfig {
    /// Puzzle, then mutual pre-shared-key proof; every session frame MACed.
    #[default]
    Keyed,
    /// 000's identity and puzzle only; logged as a warning at every start.
    PuzzleOnly,
}

/// The link between the daemons.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkConfig {
    /// `"keyed"` or `"puzzle-only"`.
    pub auth: AuthConfig,
    /// Pre-shared key file (written by `teleop keygen`); required for `"keyed"`.
    pub key_file: Option<std::path::PathBuf>,
    /// No valid frame for this long faults the session (ms), 5 ..= 10000.
    /// Absent: 50 ms with `realtime.scheduling = "fifo"`, 250 ms otherwise
    /// (see [`SimConfig::watchdog_ms`]).
    pub watchdog_ms: Option<f64>,
    /// The handshake must finish within this (ms), 100 ..= 60000.
    pub handshake_timeout_ms: f64,
    /// Consecutive rejected frames that close the session, 1 ..= 1000.
    pub max_rejected_streak: u32,
    /// Consecutive out-of-range states that close the session, 1 ..= 1000.
    pub max_invalid_streak: u32,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            auth: AuthConfig::Keyed,
            key_file: None,
            watchdog_ms: None,
            handshake_timeout_ms: 2000.0,
            max_rejected_streak: 3,
            max_invalid_streak: 3,
        }
    }
}

/// The leader daemon.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeaderDaemonConfig {
    /// Hardware backend: only `"sim"` (leader device and operator model) today.
    pub backend: String,
    /// Address the leader listens on for the follower.
    pub listen: String,
    /// Local operator endpoint (HTTP).
    pub operator: String,
    /// Bearer token file of the operator endpoint (written by `teleop keygen
    /// --operator FILE`, mode 0600). With it every `POST` needs
    /// `Authorization: Bearer <token>`, and so does `GET /status` unless
    /// `operator` is a loopback address. Required when it is not.
    pub operator_token_file: Option<std::path::PathBuf>,
    /// Follower identities allowed to connect.
    pub allowed_identities: Vec<String>,
    /// Scenario whose start pose and operator script the sim backend plays.
    pub scenario: String,
    /// The sim operator plays the script this many times faster than real time, 0.1 ..= 20.
    pub script_rate: f64,
    /// Script time (s) the sim operator starts from, 0 ..= the scenario's duration.
    pub script_start_s: f64,
    /// Handshakes that may run side by side, 1 ..= 1024; a connection beyond
    /// this evicts the oldest pending one, so idle connections cannot keep the
    /// follower out.
    pub max_pending_handshakes: u32,
}

impl Default for LeaderDaemonConfig {
    fn default() -> Self {
        Self {
            backend: "sim".into(),
            listen: "127.0.0.1:7700".into(),
            operator: "127.0.0.1:7701".into(),
            operator_token_file: None,
            allowed_identities: vec!["follower-1".into()],
            scenario: "ee-contact".into(),
            script_rate: 1.0,
            script_start_s: 0.0,
            max_pending_handshakes: 16,
        }
    }
}

/// The follower daemon.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FollowerDaemonConfig {
    /// Hardware backend: only `"sim"` (hydraulic arm and environment) today.
    pub backend: String,
    /// Leader address to connect to.
    pub connect: String,
    /// Local operator endpoint (HTTP).
    pub operator: String,
    /// Bearer token file of the operator endpoint (written by `teleop keygen
    /// --operator FILE`, mode 0600). With it every `POST` needs
    /// `Authorization: Bearer <token>`, and so does `GET /status` unless
    /// `operator` is a loopback address. Required when it is not.
    pub operator_token_file: Option<std::path::PathBuf>,
    /// Identity presented to the leader.
    pub identity: String,
    /// Scenario whose start pose and wall the sim backend uses.
    pub scenario: String,
    /// First reconnection delay after a loss (ms), doubled up to `reconnect_max_ms`.
    pub reconnect_min_ms: f64,
    /// Longest reconnection delay (ms).
    pub reconnect_max_ms: f64,
    /// Read is refused while any joint differs from the leader by more (deg), 0.1 ..= 180.
    pub max_misalignment_deg: f64,
    /// Category-1 stop: on a link fault during teleoperation the follower holds
    /// its pose under control this long before the amplifiers go off (ms),
    /// 0 ..= 5000; 0 = category 0 (off at once). See `SAFETY.md`.
    pub controlled_stop_ms: f64,
}

impl Default for FollowerDaemonConfig {
    fn default() -> Self {
        Self {
            backend: "sim".into(),
            connect: "127.0.0.1:7700".into(),
            operator: "127.0.0.1:7702".into(),
            operator_token_file: None,
            identity: "follower-1".into(),
            scenario: "ee-contact".into(),
            reconnect_min_ms: 100.0,
            reconnect_max_ms: 2000.0,
            max_misalignment_deg: 5.0,
            controlled_stop_ms: 300.0,
        }
    }
}

/// How strictly a daemon applies its real-time set-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RealtimeMode {
    /// Refuse to start unless every step is permitted; the error names the
    /// capability or the rlimit to grant.
    Require,
    /// Apply what is permitted, log one warning naming the rest, and go on.
    #[default]
    Try,
    /// Touch nothing: the threads keep the scheduling they were started with.
    Off,
}

/// Scheduling policy of the control thread (the network threads get the same).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Scheduling {
    /// `SCHED_FIFO` at `priority`: runs before every normal thread on its core.
    #[default]
    Fifo,
    /// `SCHED_OTHER`, the normal time-sharing policy.
    Other,
}

/// The daemons' control loops and their real-time set-up.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RealtimeConfig {
    /// A tick that starts later than this after its deadline is a deadline miss (ms), 0.1 ..= 1000.
    pub miss_threshold_ms: f64,
    /// Consecutive deadline misses that fault the control loop, 1 ..= 10000.
    pub max_miss_streak: u32,
    /// A single tick later than this powers down (ms), 1 ..= 10000. Absent: 60 %
    /// of the link watchdog, so the local loop gives up before the partner's
    /// watchdog does (30 ms with the 50 ms watchdog, 150 ms with 250 ms). 40 %
    /// (20 ms) tripped on this VM's 21-22 ms hypervisor stalls, which no guest
    /// priority prevents (README, "Real time").
    pub max_stall_ms: Option<f64>,
    /// `"require"`, `"try"` (default) or `"off"`.
    pub mode: RealtimeMode,
    /// `"fifo"` (default) or `"other"`.
    pub scheduling: Scheduling,
    /// `SCHED_FIFO` priority of the control thread, 1 ..= 99; the network
    /// threads run one below it (at least 1).
    pub priority: u8,
    /// Core the control thread is pinned to (index as in `/proc/cpuinfo`),
    /// 0 ..= 1023; absent: not pinned. The network threads are never pinned.
    pub cpu: Option<usize>,
    /// Lock all current and future memory (`mlockall(MCL_CURRENT | MCL_FUTURE)`),
    /// so that no page fault stalls the loop.
    pub lock_memory: bool,
    /// Timer slack of the daemon's threads (ns), 1 ..= 1e9 (`PR_SET_TIMERSLACK`;
    /// the kernel default is 50 µs; it only matters under `SCHED_OTHER`).
    pub timer_slack_ns: u64,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            miss_threshold_ms: 5.0,
            max_miss_streak: 5,
            max_stall_ms: None,
            mode: RealtimeMode::Try,
            scheduling: Scheduling::Fifo,
            priority: 80,
            cpu: None,
            lock_memory: true,
            timer_slack_ns: 1,
        }
    }
}

impl RealtimeConfig {
    /// Whether the threads are meant to run under `SCHED_FIFO` (mode not "off").
    pub fn wants_fifo(&self) -> bool {
        self.mode != RealtimeMode::Off && self.scheduling == Scheduling::Fifo
    }

    /// The set-up of the network (tokio) threads: the same policy one priority
    /// below the control thread (at least 1), not pinned, memory locking left
    /// to the control thread (it is process-wide).
    pub fn for_network(&self) -> Self {
        Self {
            priority: self.priority.saturating_sub(1).max(1),
            cpu: None,
            lock_memory: false,
            ..self.clone()
        }
    }
}

/// Timing and seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Control period (ms), 0.1 ..= 10. Default 1 (1 kHz).
    pub period_ms: f64,
    /// Seed of all random sources (encoder and pressure noise).
    pub seed: u64,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            period_ms: 1.0,
            seed: 1,
        }
    }
}

/// Sliding perturbation observer gains: designed from a pole (eq 34) unless
/// explicit gains or a preset are given.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ObserverConfig {
    /// Desired triple pole `λd` per joint (rad/s), 0.1 ..= 1000.
    pub lambda_d: [f64; 3],
    /// Boundary layer `ε0` per joint (deg), 1e-4 ..= 90.
    pub eps0_deg: [f64; 3],
    /// Explicit `k1` (rad/s); with `k2` and `alpha3`, replaces the pole design
    /// after a stability check.
    pub k1: Option<[f64; 3]>,
    /// Explicit `k2` (rad/s²).
    pub k2: Option<[f64; 3]>,
    /// Explicit `α3` (s^-½).
    pub alpha3: Option<[f64; 3]>,
    /// `"table1"` (000 Table 1 with α3 from eq 34) or `"table1-literal"`
    /// (refused: its link-2 α3 = 10 is unstable). Overrides the rest.
    pub preset: Option<String>,
}

impl Default for ObserverConfig {
    /// `λd = 60 rad/s`, `ε0 = 1°` on every joint, designed by eq 34.
    fn default() -> Self {
        Self {
            lambda_d: [60.0; 3],
            eps0_deg: [1.0; 3],
            k1: None,
            k2: None,
            alpha3: None,
            preset: None,
        }
    }
}

/// Follower TSMCSPO settings.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FollowerConfig {
    /// Observer.
    pub observer: ObserverConfig,
    /// `β` of eq 39 (rad^(1−r)/s), 1e-3 ..= 1e4.
    pub beta: [f64; 3],
    /// Terminal exponent `r`, 0.05 ..= 0.99.
    pub r: [f64; 3],
    /// `Δ` of eq 9 (deg), 1e-6 ..= 1.
    pub delta_deg: [f64; 3],
    /// Reaching gain `η3` of eq 26, 0 ..= 1e4.
    pub eta3: [f64; 3],
    /// Perturbation bound `Γ` of eq 26 (rad/s²), 0 ..= 1e5.
    pub gamma: [f64; 3],
    /// Boundary layer on `ŝ` (deg/s); 0 = pure sign. 0 ..= 1000.
    pub boundary_layer_deg_s: [f64; 3],
    /// Sign of the target-impedance feed-forward (ERRATA 8).
    pub feedforward: ImpedanceFeedforward,
    /// Valve force-loop bandwidth (rad/s), 1 ..= 2000.
    pub force_loop_bandwidth: f64,
    /// Largest joint torque the controller commands (N·m), 1 ..= 1e5.
    pub torque_limit: [f64; 3],
    /// Runaway supervision.
    pub safety: FollowerSafetyConfig,
}

impl Default for FollowerConfig {
    fn default() -> Self {
        Self {
            observer: ObserverConfig::default(),
            beta: [10.0; 3],
            r: [0.7; 3],
            delta_deg: [1e-3; 3],
            eta3: [5.0; 3],
            gamma: [10.0; 3],
            boundary_layer_deg_s: [60.0; 3],
            feedforward: ImpedanceFeedforward::Corrected,
            force_loop_bandwidth: 150.0,
            torque_limit: [800.0, 4000.0, 1500.0],
            safety: FollowerSafetyConfig::default(),
        }
    }
}

/// Leader impedance settings (eq 38).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeaderConfig {
    /// Observer estimating `θ̂, θ̂̇, τ̂_h`.
    pub observer: ObserverConfig,
    /// Target inertia `J_d` (kg·m²), 1e-4 ..= 100.
    pub target_inertia: [f64; 3],
    /// Target damping `B_d` (N·m·s/rad), 0 ..= 1000.
    pub target_damping: [f64; 3],
    /// Target stiffness `K` (N·m/rad), 0 ..= 1000.
    pub target_stiffness: [f64; 3],
    /// Force-reflection gain `k_f` (leader N·m per follower N·m), 0 ..= 1.
    pub force_gain: [f64; 3],
}

impl Default for LeaderConfig {
    fn default() -> Self {
        Self {
            observer: ObserverConfig::default(),
            target_inertia: [0.06, 0.06, 0.04],
            target_damping: [0.8, 0.8, 0.5],
            target_stiffness: [0.5, 0.5, 0.5],
            force_gain: [0.02; 3],
        }
    }
}

/// Model mismatch: the true value is the nominal one times `1 + x`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MismatchConfig {
    /// Masses and inertias, −0.9 ..= 10. Default 0.15.
    pub inertia: f64,
    /// Viscous damping, −0.9 ..= 10. Default 0.3.
    pub damping: f64,
    /// Oil bulk modulus seen by the valve force loop, −0.9 ..= 10. Default −0.2
    /// (the real oil holds more air than the nominal model assumes).
    pub bulk_modulus: f64,
}

impl Default for MismatchConfig {
    fn default() -> Self {
        Self {
            inertia: 0.15,
            damping: 0.3,
            bulk_modulus: -0.2,
        }
    }
}

/// The operator's hand.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OperatorConfig {
    /// Hand stiffness (N·m/rad), 0 ..= 1000.
    pub stiffness: [f64; 3],
    /// Hand damping (N·m·s/rad), 0 ..= 100.
    pub damping: [f64; 3],
}

impl Default for OperatorConfig {
    fn default() -> Self {
        Self {
            stiffness: [60.0, 60.0, 40.0],
            damping: [2.0, 2.0, 1.5],
        }
    }
}

/// The wall of the contact scenarios.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvironmentConfig {
    /// `"stiff"` or `"compliant"`; `stiffness`/`damping` override it.
    pub preset: String,
    /// Contact stiffness (N·m/rad), 1 ..= 1e7.
    pub stiffness: Option<f64>,
    /// Contact damping (N·m·s/rad), 0 ..= 1e5.
    pub damping: Option<f64>,
    /// Contact position of the end effector (deg), −10 ..= 100.
    pub position_deg: f64,
}

impl Default for EnvironmentConfig {
    fn default() -> Self {
        Self {
            preset: "stiff".into(),
            stiffness: None,
            damping: None,
            position_deg: 45.0,
        }
    }
}

impl EnvironmentConfig {
    /// Resolved `(stiffness, damping)`.
    pub fn contact(&self) -> (f64, f64) {
        let (k, b) = teleop_sim::environment::preset(&self.preset).unwrap_or((6.0e4, 600.0));
        (self.stiffness.unwrap_or(k), self.damping.unwrap_or(b))
    }
}

/// Range checks that name the file and the key.
pub struct Checker<'a> {
    /// File named in messages.
    pub file: &'a str,
}

impl Checker<'_> {
    /// `value` must be finite and within `min ..= max`.
    ///
    /// # Errors
    /// [`ConfigError::OutOfRange`] naming `key`.
    pub fn range(&self, key: &str, value: f64, min: f64, max: f64) -> Result<(), ConfigError> {
        if value.is_finite() && value >= min && value <= max {
            Ok(())
        } else {
            Err(ConfigError::OutOfRange {
                file: self.file.into(),
                key: key.into(),
                value,
                min,
                max,
            })
        }
    }

    /// Every element of `values` within `min ..= max`; keys are `key[i]`.
    ///
    /// # Errors
    /// [`ConfigError::OutOfRange`] for the first bad element.
    pub fn all(&self, key: &str, values: &[f64], min: f64, max: f64) -> Result<(), ConfigError> {
        for (i, &v) in values.iter().enumerate() {
            self.range(&format!("{key}[{i}]"), v, min, max)?;
        }
        Ok(())
    }

    /// An [`ConfigError::Invalid`] for `key`.
    pub fn invalid(&self, key: &str, message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.into(),
            key: key.into(),
            message: message.into(),
        }
    }
}

impl SimConfig {
    /// Load and validate a TOML file.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file and, for bad values, the key.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: file.clone(),
            source,
        })?;
        Self::parse(&text, &file)
    }

    /// Parse and validate TOML text; `file` is used in messages.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file and, for bad values, the key.
    pub fn parse(text: &str, file: &str) -> Result<Self, ConfigError> {
        let cfg: SimConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.into(),
            message: e.to_string(),
        })?;
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// Check every value against its documented range.
    ///
    /// # Errors
    /// [`ConfigError::OutOfRange`] or [`ConfigError::Invalid`] for the first bad key.
    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let c = Checker { file };
        c.range("run.period_ms", self.run.period_ms, 0.1, 10.0)?;
        for (side, o) in [
            ("follower", &self.follower.observer),
            ("leader", &self.leader.observer),
        ] {
            c.all(
                &format!("{side}.observer.lambda_d"),
                &o.lambda_d,
                0.1,
                1000.0,
            )?;
            c.all(
                &format!("{side}.observer.eps0_deg"),
                &o.eps0_deg,
                1e-4,
                90.0,
            )?;
            for (name, v) in [("k1", &o.k1), ("k2", &o.k2), ("alpha3", &o.alpha3)] {
                if let Some(v) = v {
                    c.all(&format!("{side}.observer.{name}"), v, 0.0, 1e7)?;
                }
            }
            let explicit = [o.k1.is_some(), o.k2.is_some(), o.alpha3.is_some()];
            if explicit.iter().any(|&b| b) && !explicit.iter().all(|&b| b) {
                return Err(c.invalid(
                    &format!("{side}.observer"),
                    "explicit gains need all of k1, k2 and alpha3",
                ));
            }
            if let Some(p) = &o.preset {
                if p != "table1" && p != "table1-literal" {
                    return Err(c.invalid(
                        &format!("{side}.observer.preset"),
                        format!("unknown preset {p:?}; use \"table1\" or \"table1-literal\""),
                    ));
                }
            }
        }
        let f = &self.follower;
        c.all("follower.beta", &f.beta, 1e-3, 1e4)?;
        c.all("follower.r", &f.r, 0.05, 0.99)?;
        c.all("follower.delta_deg", &f.delta_deg, 1e-6, 1.0)?;
        c.all("follower.eta3", &f.eta3, 0.0, 1e4)?;
        c.all("follower.gamma", &f.gamma, 0.0, 1e5)?;
        c.all(
            "follower.boundary_layer_deg_s",
            &f.boundary_layer_deg_s,
            0.0,
            1000.0,
        )?;
        c.range(
            "follower.force_loop_bandwidth",
            f.force_loop_bandwidth,
            1.0,
            2000.0,
        )?;
        c.all("follower.torque_limit", &f.torque_limit, 1.0, 1e5)?;
        f.safety.validate(&c)?;
        let l = &self.leader;
        c.all("leader.target_inertia", &l.target_inertia, 1e-4, 100.0)?;
        c.all("leader.target_damping", &l.target_damping, 0.0, 1000.0)?;
        c.all("leader.target_stiffness", &l.target_stiffness, 0.0, 1000.0)?;
        c.all("leader.force_gain", &l.force_gain, 0.0, 1.0)?;
        let m = &self.mismatch;
        c.range("mismatch.inertia", m.inertia, -0.9, 10.0)?;
        c.range("mismatch.damping", m.damping, -0.9, 10.0)?;
        c.range("mismatch.bulk_modulus", m.bulk_modulus, -0.9, 10.0)?;
        self.validate_plant(&c)?;
        let d = &self.leader_device;
        c.all("leader_device.inertia", &d.inertia, 1e-5, 10.0)?;
        c.all("leader_device.damping", &d.damping, 0.0, 100.0)?;
        c.all("leader_device.coulomb", &d.coulomb, 0.0, 100.0)?;
        c.all("leader_device.torque_limit", &d.torque_limit, 0.01, 1000.0)?;
        c.range(
            "leader_device.encoder.noise_std_deg",
            d.encoder.noise_std.to_degrees(),
            0.0,
            5.0,
        )?;
        c.range("leader_device.substeps", d.substeps as f64, 1.0, 100.0)?;
        c.all("operator.stiffness", &self.operator.stiffness, 0.0, 1000.0)?;
        c.all("operator.damping", &self.operator.damping, 0.0, 100.0)?;
        let e = &self.environment;
        if teleop_sim::environment::preset(&e.preset).is_none() {
            return Err(c.invalid(
                "environment.preset",
                format!(
                    "unknown preset {:?}; use \"stiff\" or \"compliant\"",
                    e.preset
                ),
            ));
        }
        if let Some(k) = e.stiffness {
            c.range("environment.stiffness", k, 1.0, 1e7)?;
        }
        if let Some(b) = e.damping {
            c.range("environment.damping", b, 0.0, 1e5)?;
        }
        c.range("environment.position_deg", e.position_deg, -10.0, 100.0)?;
        self.validate_daemons(&c)
    }

    fn validate_daemons(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        let l = &self.link;
        if let Some(w) = l.watchdog_ms {
            c.range("link.watchdog_ms", w, 5.0, 10_000.0)?;
        }
        c.range(
            "link.handshake_timeout_ms",
            l.handshake_timeout_ms,
            100.0,
            60_000.0,
        )?;
        c.range(
            "link.max_rejected_streak",
            l.max_rejected_streak as f64,
            1.0,
            1000.0,
        )?;
        c.range(
            "link.max_invalid_streak",
            l.max_invalid_streak as f64,
            1.0,
            1000.0,
        )?;
        let (ld, fd) = (&self.leader_daemon, &self.follower_daemon);
        for (key, backend) in [
            ("leader_daemon.backend", &ld.backend),
            ("follower_daemon.backend", &fd.backend),
        ] {
            if backend != "sim" {
                return Err(c.invalid(
                    key,
                    format!("unknown backend {backend:?}; only \"sim\" is built in"),
                ));
            }
        }
        for (key, name) in [
            ("leader_daemon.scenario", &ld.scenario),
            ("follower_daemon.scenario", &fd.scenario),
        ] {
            if crate::scenario::find(name).is_none() {
                return Err(c.invalid(key, format!("unknown scenario {name:?}")));
            }
        }
        for (key, addr) in [
            ("leader_daemon.listen", &ld.listen),
            ("leader_daemon.operator", &ld.operator),
            ("follower_daemon.connect", &fd.connect),
            ("follower_daemon.operator", &fd.operator),
        ] {
            if addr.parse::<std::net::SocketAddr>().is_err() {
                return Err(c.invalid(
                    key,
                    format!("{addr:?} is not an address like 127.0.0.1:7700"),
                ));
            }
        }
        if ld.allowed_identities.is_empty() {
            return Err(c.invalid(
                "leader_daemon.allowed_identities",
                "no follower could ever connect",
            ));
        }
        if fd.identity.is_empty() || fd.identity.len() > 64 {
            return Err(c.invalid("follower_daemon.identity", "must be 1 to 64 bytes"));
        }
        c.range("leader_daemon.script_rate", ld.script_rate, 0.1, 20.0)?;
        let duration = crate::scenario::find(&ld.scenario).map_or(0.0, |s| s.duration);
        c.range(
            "leader_daemon.script_start_s",
            ld.script_start_s,
            0.0,
            duration,
        )?;
        c.range(
            "follower_daemon.reconnect_min_ms",
            fd.reconnect_min_ms,
            1.0,
            60_000.0,
        )?;
        c.range(
            "follower_daemon.reconnect_max_ms",
            fd.reconnect_max_ms,
            fd.reconnect_min_ms,
            600_000.0,
        )?;
        c.range(
            "follower_daemon.max_misalignment_deg",
            fd.max_misalignment_deg,
            0.1,
            180.0,
        )?;
        c.range(
            "realtime.miss_threshold_ms",
            self.realtime.miss_threshold_ms,
            0.1,
            1000.0,
        )?;
        c.range(
            "realtime.max_miss_streak",
            self.realtime.max_miss_streak as f64,
            1.0,
            10_000.0,
        )?;
        if let Some(ms) = self.realtime.max_stall_ms {
            c.range("realtime.max_stall_ms", ms, 1.0, 10_000.0)?;
        }
        c.range(
            "leader_daemon.max_pending_handshakes",
            f64::from(self.leader_daemon.max_pending_handshakes),
            1.0,
            1024.0,
        )?;
        c.range(
            "follower_daemon.controlled_stop_ms",
            fd.controlled_stop_ms,
            0.0,
            5000.0,
        )?;
        let r = &self.realtime;
        c.range("realtime.priority", r.priority as f64, 1.0, 99.0)?;
        if let Some(cpu) = r.cpu {
            c.range("realtime.cpu", cpu as f64, 0.0, 1023.0)?;
        }
        c.range("realtime.timer_slack_ns", r.timer_slack_ns as f64, 1.0, 1e9)?;
        Ok(())
    }

    fn validate_plant(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        let p = &self.plant;
        let a = &p.arm;
        for (k, v, lo, hi) in [
            ("plant.arm.base_inertia", a.base_inertia, 1e-3, 1e4),
            ("plant.arm.link2_length", a.link2_length, 0.05, 10.0),
            ("plant.arm.link2_com", a.link2_com, 0.0, 10.0),
            ("plant.arm.link2_mass", a.link2_mass, 0.1, 1e4),
            ("plant.arm.ee_com", a.ee_com, 0.0, 10.0),
            ("plant.arm.ee_mass", a.ee_mass, 0.1, 1e4),
            ("plant.arm.ee_length", a.ee_length, 0.01, 10.0),
            ("plant.base.torque_limit", p.base.torque_limit, 1.0, 1e5),
            ("plant.base.time_constant", p.base.time_constant, 1e-5, 1.0),
            ("plant.base.coulomb", p.base.coulomb, 0.0, 1e4),
            (
                "plant.encoder.noise_std_deg",
                p.encoder.noise_std.to_degrees(),
                0.0,
                5.0,
            ),
            ("plant.pressure_noise_std", p.pressure_noise_std, 0.0, 1e7),
            ("plant.substeps", p.substeps as f64, 1.0, 100.0),
        ] {
            c.range(k, v, lo, hi)?;
        }
        c.all("plant.joint_damping", &p.joint_damping, 0.0, 1e5)?;
        for (i, cyl) in p.cylinders.iter().enumerate() {
            cyl.validate().map_err(|field| {
                c.invalid(&format!("plant.cylinders[{i}].{field}"), "physically meaningless value (must be positive; annulus < piston; tank < supply; joint_min < joint_max; mount angle within (0, 180) deg)")
            })?;
            c.range(
                &format!("plant.cylinders[{i}].valve_time_constant"),
                cyl.valve_time_constant,
                1e-4,
                0.1,
            )?;
        }
        Ok(())
    }

    /// The single-tick lateness that powers down (ms): `realtime.max_stall_ms`,
    /// or 60 % of the link watchdog.
    pub fn max_stall_ms(&self) -> f64 {
        self.realtime
            .max_stall_ms
            .unwrap_or(0.6 * self.watchdog_ms())
    }

    /// Control period (s).
    pub fn period(&self) -> f64 {
        self.run.period_ms * 1e-3
    }

    /// The link watchdog in effect (ms): `link.watchdog_ms` if given, else
    /// 50 ms when the threads are meant to run under `SCHED_FIFO`
    /// (`realtime.scheduling = "fifo"`, mode not "off") and 250 ms otherwise.
    /// At normal priority on a loaded 2-core VM the loop's lateness reached
    /// tens of ms, which a 50 ms watchdog would take for a dead link.
    pub fn watchdog_ms(&self) -> f64 {
        self.link
            .watchdog_ms
            .unwrap_or(if self.realtime.wants_fifo() {
                50.0
            } else {
                250.0
            })
    }
}
