//! `[follower.safety]`: the limits of the follower's runaway supervision
//! (`teleop_control::supervision`), declared beside their validation.

use super::{Checker, ConfigError};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use teleop_control::station::RunawayLimits;

/// Runaway supervision of the follower. Crossing any limit writes the safe
/// command in the same tick and powers the amplifiers down (see `SAFETY.md`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FollowerSafetyConfig {
    /// Largest `|x − x_m|` per joint (deg), 0.5 ..= 180. Default 45: contact is
    /// a legitimate following error in bilateral control (the operator pushes
    /// the leader past the wall the follower rests on: over 15° in `ee-contact`
    /// played at 4×), so this is the backstop for a runaway; the pressure,
    /// speed and saturation checks catch one sooner.
    pub max_following_error_deg: [f64; 3],
    /// Largest follower joint speed (deg/s), 1 ..= 2000, measured from the
    /// encoders. Default 360: after a host stall of 30-50 ms the end effector
    /// catches up with the leader at up to 193°/s (`scripts/soak`); a runaway at
    /// full spool is faster, and the pressure checks catch a failed transducer
    /// first.
    pub max_velocity_deg_s: [f64; 3],
    /// Lowest plausible chamber pressure (Pa, absolute), −1e6 ..= 1e6. Default
    /// −0.2 MPa: a 4-20 mA transducer with a broken loop reads below zero.
    pub pressure_min_pa: f64,
    /// Highest plausible chamber pressure (Pa), 1e5 ..= 1e8. Default 20 MPa,
    /// above the 14 MPa supply plus the transient of a stiff impact.
    pub pressure_max_pa: f64,
    /// Fastest plausible change of a chamber pressure (Pa/s), 1e6 ..= 1e12.
    /// Default 3000 MPa/s: ten times the fastest change of the default
    /// scenarios (300 MPa/s, `all-free`, before link 2's force loop went to
    /// 100 rad/s; 159 MPa/s since), above the fastest healthy cell of
    /// `teleop sim --sweep` (2330 MPa/s: `all-free` at damping −50 %, bulk
    /// modulus +40 %, flow gain +20 %, which the old 2000 faulted; 440 MPa/s
    /// since), below
    /// the step of a transducer that dies from above 3 MPa in one 1 ms tick
    /// (see `SAFETY.md` for how it was measured).
    pub max_pressure_rate_pa_s: f64,
    /// A reading frozen bit for bit this long while its valve is open is a
    /// stuck transducer (ms), 5 ..= 10000. Default 100.
    pub stuck_ms: f64,
    /// "Working" for the stuck check: |spool| at least this (normalised),
    /// 0.01 ..= 1. Default 0.2.
    pub stuck_spool: f64,
    /// ... or the joint moving at least this fast (deg/s), 0.01 ..= 100. Default 1.
    pub stuck_velocity_deg_s: f64,
    /// A reading equal bit for bit to the one before over this many
    /// successive samples is stuck, whatever the valve and the joint do:
    /// 0 (off) or 5 ..= 10000. Default 30 (30 ms at 1 kHz). Set it only
    /// where each transducer's noise at the ADC is at least one count (the
    /// default simulated one: 10 kPa on 6.1 kPa counts); below that a steady
    /// pressure may read one count for long, so set 0 and rely on the rules
    /// above. A simulated plant with quieter transducers is refused with the
    /// rule on. Why 30 is safe: `teleop_control::supervision`, `SAFETY.md`.
    pub stuck_identical_samples: u32,
    /// The torque command may sit at its limit this long (ms), 1 ..= 60000. Default 500.
    pub max_saturation_ms: f64,
}

impl Default for FollowerSafetyConfig {
    fn default() -> Self {
        Self {
            max_following_error_deg: [45.0; 3],
            max_velocity_deg_s: [360.0; 3],
            pressure_min_pa: -0.2e6,
            pressure_max_pa: 20e6,
            max_pressure_rate_pa_s: 3e9,
            stuck_ms: 100.0,
            stuck_spool: 0.2,
            stuck_velocity_deg_s: 1.0,
            stuck_identical_samples: 30,
            max_saturation_ms: 500.0,
        }
    }
}

impl FollowerSafetyConfig {
    /// Range-check every key.
    ///
    /// # Errors
    /// [`ConfigError::OutOfRange`] naming the key.
    pub fn validate(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        let k = |s: &str| format!("follower.safety.{s}");
        c.all(
            &k("max_following_error_deg"),
            &self.max_following_error_deg,
            0.5,
            180.0,
        )?;
        c.all(
            &k("max_velocity_deg_s"),
            &self.max_velocity_deg_s,
            1.0,
            2000.0,
        )?;
        c.range(&k("pressure_min_pa"), self.pressure_min_pa, -1e6, 1e6)?;
        c.range(&k("pressure_max_pa"), self.pressure_max_pa, 1e5, 1e8)?;
        if self.pressure_max_pa <= self.pressure_min_pa {
            return Err(c.invalid(&k("pressure_max_pa"), "must be above pressure_min_pa"));
        }
        c.range(
            &k("max_pressure_rate_pa_s"),
            self.max_pressure_rate_pa_s,
            1e6,
            1e12,
        )?;
        c.range(&k("stuck_ms"), self.stuck_ms, 5.0, 10_000.0)?;
        c.range(&k("stuck_spool"), self.stuck_spool, 0.01, 1.0)?;
        c.range(
            &k("stuck_velocity_deg_s"),
            self.stuck_velocity_deg_s,
            0.01,
            100.0,
        )?;
        if self.stuck_identical_samples != 0 {
            c.range(
                &k("stuck_identical_samples"),
                f64::from(self.stuck_identical_samples),
                5.0,
                10_000.0,
            )?;
        }
        c.range(
            &k("max_saturation_ms"),
            self.max_saturation_ms,
            1.0,
            60_000.0,
        )
    }

    /// The limits in SI.
    pub fn limits(&self) -> RunawayLimits<3> {
        RunawayLimits {
            following_error: Vector3::from(self.max_following_error_deg.map(f64::to_radians)),
            velocity: Vector3::from(self.max_velocity_deg_s.map(f64::to_radians)),
            pressure_min: self.pressure_min_pa,
            pressure_max: self.pressure_max_pa,
            pressure_rate: self.max_pressure_rate_pa_s,
            stuck_time: self.stuck_ms * 1e-3,
            stuck_spool: self.stuck_spool,
            stuck_velocity: self.stuck_velocity_deg_s.to_radians(),
            stuck_identical_samples: self.stuck_identical_samples,
            saturation_time: self.max_saturation_ms * 1e-3,
        }
    }
}
