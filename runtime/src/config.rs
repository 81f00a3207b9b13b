//! Configuration of `teleop sim`: TOML into typed structs.
//!
//! Every section and key is optional and defaults to the values in
//! `configs/sim.toml`, which documents each key with its unit and range.
//! Angles are given in degrees (keys end in `_deg`), everything else in SI;
//! the conversion to radians happens once, here. Unknown keys are rejected
//! (`deny_unknown_fields`), and [`SimConfig::validate`] rejects out-of-range
//! values with the file, the key, the value and the allowed range.
//!
//! Each group of sections is declared, with its defaults and its range
//! checks, in a module of its own: `control` (controllers and plant
//! settings), `model` (`[nominal]`), `sim_link` (`[sim_link]`), `safety`
//! (`[follower.safety]`), `daemon` (`[link]` and the two daemon sections),
//! `realtime` (`[realtime]`), `alignment` (`[alignment]`), `gains` (`[gains]`),
//! `plant` (the range checks of `[plant]`).

use serde::{Deserialize, Serialize};
use std::path::Path;
use teleop_sim::{HydraulicArmParams, LeaderDeviceParams};

mod alignment;
mod cartesian;
mod cartesian_gains;
mod checker;
mod control;
mod daemon;
mod gains;
mod hardware;
mod lengths;
mod model;
mod plant;
mod realtime;
mod safety;
mod scheme;
mod sim_link;
mod system;
mod wrist_sensor;
pub use alignment::AlignmentConfig;
pub use cartesian::{CartesianConfig, ContactEstimate, Identification};
pub use cartesian_gains::CartesianGains;
pub use checker::Checker;
pub use control::{
    EnvironmentConfig, FollowerConfig, LeaderConfig, MismatchConfig, ObserverConfig,
    OperatorConfig, PdConfig, RunConfig,
};
pub use daemon::{
    is_host_port, AuthConfig, FollowerDaemonConfig, LeaderDaemonConfig, LinkConfig, OnLeaderStop,
    TransportConfig,
};
pub use gains::{GainBounds, GainsConfig, OutOfBounds};
pub use hardware::HardwareConfig;
pub use model::NominalConfig;
pub use realtime::{RealtimeConfig, RealtimeMode, Scheduling};
pub use safety::FollowerSafetyConfig;
pub use scheme::{
    FourChannelConfig, KfbConfig, ModelMediatedConfig, PassivityConfig, PebConfig, SchemesConfig,
    SensorConfig, WaveConfig, WaveIntegralConfig,
};
pub use sim_link::SimLinkConfig;
pub use system::{device_name, robot_name, Device, Robot, System, CARTESIAN_SCHEMES};
pub use wrist_sensor::WristSensorConfig;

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
    /// The follower's manipulator: `"hydraulic-3dof"` (000, the default) or
    /// `"crs-a465"` (001). The follower daemon uses it.
    pub robot: Robot,
    /// The leader's device: `"leader-3dof"` (000, the default) or
    /// `"twin-pantograph"` (001). The leader daemon uses it.
    pub device: Device,
    /// The bilateral scheme both stations run (both daemons must agree).
    pub scheme: teleop_control::scheme::bilateral::Scheme,
    /// The schemes' gains.
    pub schemes: SchemesConfig,
    /// The passivity observer and controller.
    pub passivity: PassivityConfig,
    /// Timing and seed.
    pub run: RunConfig,
    /// Follower (TSMCSPO) controller.
    pub follower: FollowerConfig,
    /// Leader (impedance) controller.
    pub leader: LeaderConfig,
    /// The model the controllers use.
    pub nominal: NominalConfig,
    /// Shortcut that scales the true plants of `[plant]` and `[leader_device]`.
    pub mismatch: MismatchConfig,
    /// True hydraulic arm.
    pub plant: HydraulicArmParams,
    /// True leader device.
    pub leader_device: LeaderDeviceParams,
    /// Operator's hand.
    pub operator: OperatorConfig,
    /// Wall used by the contact scenarios, payload of `payload`.
    pub environment: EnvironmentConfig,
    /// Delay of the link between the stations in `teleop sim`.
    pub sim_link: SimLinkConfig,
    /// Link between the daemons (both sides must agree).
    pub link: LinkConfig,
    /// The leader daemon.
    pub leader_daemon: LeaderDaemonConfig,
    /// The follower daemon.
    pub follower_daemon: FollowerDaemonConfig,
    /// The ramped alignment after Read (both daemons).
    pub alignment: AlignmentConfig,
    /// The daemons' control loops.
    pub realtime: RealtimeConfig,
    /// Bounds and ramp of run-time gain changes (`POST /gains`).
    pub gains: GainsConfig,
    /// The 6-DOF system's settings (`robot = "crs-a465"`).
    pub cartesian: CartesianConfig,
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
        let parse = |e: toml::de::Error| ConfigError::Parse {
            file: file.into(),
            message: e.to_string(),
        };
        let cfg: SimConfig = toml::from_str(text).map_err(parse)?;
        let given: toml::Table = toml::from_str(text).map_err(parse)?;
        if let Ok(parsed) = toml::Value::try_from(&cfg) {
            if let Some((key, n, takes)) = lengths::first_mismatch(&given, &parsed) {
                return Err(ConfigError::Invalid {
                    file: file.into(),
                    key,
                    message: format!("{n} values given; it takes {takes}"),
                });
            }
        }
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
        self.cartesian.validate(&c)?;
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
        self.alignment
            .validate(&c, &self.leader_device.torque_limit)?;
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
        c.all(
            "follower.force_loop_bandwidth",
            &f.force_loop_bandwidth,
            1.0,
            2000.0,
        )?;
        if let Some(l) = &f.estimation_lambda_d {
            c.all("follower.estimation_lambda_d", l, 0.1, 1000.0)?;
        }
        c.all("follower.valve_overlap", &f.valve_overlap, 0.0, 0.3)?;
        c.range("follower.friction_estimate", f.friction_estimate, 0.0, 2.0)?;
        c.range(
            "follower.friction_feedforward",
            f.friction_feedforward,
            0.0,
            2.0,
        )?;
        c.range(
            "follower.friction_velocity_deg_s",
            f.friction_velocity_deg_s,
            1e-4,
            100.0,
        )?;
        c.all(
            "follower.friction_memory_deg",
            &f.friction_memory_deg,
            0.0,
            5.0,
        )?;
        c.all("follower.torque_limit", &f.torque_limit, 1.0, 1e5)?;
        c.range(
            "follower.inertia_uncertainty",
            f.inertia_uncertainty,
            0.0,
            0.9,
        )?;
        c.all("follower.pd.bandwidth", &f.pd.bandwidth, 0.1, 1000.0)?;
        c.range("follower.pd.damping_ratio", f.pd.damping_ratio, 0.1, 10.0)?;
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
        c.range("mismatch.flow_gain", m.flow_gain, -0.9, 10.0)?;
        c.range("mismatch.payload_kg", m.payload_kg, 0.0, 200.0)?;
        self.nominal.validate(&c)?;
        self.validate_plant(&c)?;
        self.sim_link.validate(&c)?;
        self.schemes.validate(&c)?;
        if self.robot == Robot::CrsA465 || self.device == Device::TwinPantograph {
            self.cartesian_scheme(file)?;
        }
        self.passivity.validate(&c)?;
        let scheme = teleop_control::scheme::bilateral::Scheme::TsmcspoImpedance;
        if self.scheme != scheme && self.leader.force_gain.iter().any(|&k| k <= 0.0) {
            return Err(c.invalid(
                "leader.force_gain",
                format!(
                    "scheme {:?} scales the channel's torques by it: every joint's must be > 0",
                    self.scheme.name()
                ),
            ));
        }
        self.gains
            .validate(&c, &self.leader, self.scheme != scheme)?;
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
        let o = &self.operator;
        c.all("operator.damping", &o.damping, 0.0, 100.0)?;
        c.range("operator.reflex_delay_ms", o.reflex_delay_ms, 0.0, 300.0)?;
        c.range("operator.reflex_share", o.reflex_share, 0.0, 1.0)?;
        c.range("operator.tremor_deg", o.tremor_deg, 0.0, 2.0)?;
        c.range("operator.tremor_hz", o.tremor_hz, 1.0, 30.0)?;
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
            c.range("environment.stiffness", k, 1.0, 1e8)?;
        }
        if let Some(b) = e.damping {
            c.range("environment.damping", b, 0.0, 1e6)?;
        }
        c.range("environment.friction", e.friction, 0.0, 2.0)?;
        c.range("environment.position_deg", e.position_deg, -10.0, 100.0)?;
        c.range("environment.tilt_deg", e.tilt_deg, -45.0, 45.0)?;
        c.range("environment.payload_kg", e.payload_kg, 0.0, 200.0)?;
        self.validate_daemons(&c)?;
        self.realtime.validate(&c)
    }

    /// The single-tick lateness that powers down (ms): `realtime.max_stall_ms`,
    /// or the link watchdog in effect.
    pub fn max_stall_ms(&self) -> f64 {
        self.realtime.max_stall_ms.unwrap_or(self.watchdog_ms())
    }

    /// The system both sides run, for `teleop sim` (which runs both): the
    /// `robot` and the `device` must belong to the same one.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming both values when they do not.
    pub fn system(&self, file: &str) -> Result<System, ConfigError> {
        let (follower, leader) = (System::of_robot(self.robot), System::of_device(self.device));
        if follower == leader {
            return Ok(follower);
        }
        let (r, d) = follower.keys();
        Err(Checker { file }.invalid(
            "robot",
            format!(
                "robot = \"{}\" and device = \"{}\" are not one system; robot = \"{}\" goes with device = \"{}\"",
                robot_name(self.robot),
                device_name(self.device),
                robot_name(r),
                device_name(d)
            ),
        ))
    }

    /// The scheme of the 6-DOF system (`robot = "crs-a465"`) from `scheme`
    /// and `[schemes.peb] form` ([`system::cartesian_scheme`]).
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the key of a value the 6-DOF system
    /// does not support.
    pub fn cartesian_scheme(
        &self,
        file: &str,
    ) -> Result<teleop_control::cartesian::scheme::CartesianScheme, ConfigError> {
        system::cartesian_scheme(self.scheme, &self.schemes, &Checker { file })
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
    /// Rounded to whole ms, as the handshake carries it (`watchdog_ms`,
    /// PROTOCOL.md §3.5): both sides then watch with the value they agreed.
    pub fn watchdog_ms(&self) -> f64 {
        self.link
            .watchdog_ms
            .unwrap_or(if self.realtime.wants_fifo() {
                50.0
            } else {
                250.0
            })
            .round()
    }
}
