//! `[alignment]`: the ramped alignment after Read (`teleop_control::align`).
//! The follower daemon uses the path and its tolerance, the leader daemon
//! the spring; each reads its own file.

use super::{Checker, ConfigError};
use serde::{Deserialize, Serialize};
use teleop_control::align::{AlignParams, HoldSpring};
use teleop_control::JointVector;

/// The alignment's path, tolerance and the leader's spring.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlignmentConfig {
    /// Largest follower joint speed on the path (deg/s), 0.5 ..= 90.
    pub speed_deg_s: f64,
    /// Largest joint acceleration on the path (deg/s²), 1 ..= 3600.
    pub acceleration_deg_s2: f64,
    /// Teleoperation starts once the path and the follower are both within
    /// this of the leader on every joint (deg), 0.05 ..= 10.
    pub tolerance_deg: f64,
    /// The leader's spring about its pose at Read, per joint (N·m/rad), 0 ..= 100.
    pub leader_stiffness: [f64; 3],
    /// The spring's damping (N·m·s/rad), 0 ..= 10.
    pub leader_damping: [f64; 3],
    /// The spring's largest torque (N·m), 0 ..= 20 (and within the motor's limit).
    pub leader_max_torque: [f64; 3],
}

impl Default for AlignmentConfig {
    /// 15°/s (the path cruising at 12°/s) and 30°/s²: 30° in 2.9 s, a tenth of the runaway
    /// supervisor's 360°/s bound; 1°, a fifth of the old refusal's 5°; a
    /// spring of 5 N·m/rad (0.09 N·m per degree, a tenth of the simulated
    /// hand's 60) bounded at 1 N·m, a twentieth of the motors' 20.
    fn default() -> Self {
        Self {
            speed_deg_s: 15.0,
            acceleration_deg_s2: 30.0,
            tolerance_deg: 1.0,
            leader_stiffness: [5.0; 3],
            leader_damping: [0.2; 3],
            leader_max_torque: [1.0; 3],
        }
    }
}

impl AlignmentConfig {
    /// Check every value against its range.
    ///
    /// # Errors
    /// [`ConfigError`] naming the key.
    pub fn validate(&self, c: &Checker<'_>, motor_limit: &[f64; 3]) -> Result<(), ConfigError> {
        c.range("alignment.speed_deg_s", self.speed_deg_s, 0.5, 90.0)?;
        c.range(
            "alignment.acceleration_deg_s2",
            self.acceleration_deg_s2,
            1.0,
            3600.0,
        )?;
        c.range("alignment.tolerance_deg", self.tolerance_deg, 0.05, 10.0)?;
        c.all(
            "alignment.leader_stiffness",
            &self.leader_stiffness,
            0.0,
            100.0,
        )?;
        c.all("alignment.leader_damping", &self.leader_damping, 0.0, 10.0)?;
        c.all(
            "alignment.leader_max_torque",
            &self.leader_max_torque,
            0.0,
            20.0,
        )?;
        for (j, (&bound, &limit)) in self.leader_max_torque.iter().zip(motor_limit).enumerate() {
            if bound > limit {
                return Err(c.invalid(
                    &format!("alignment.leader_max_torque[{j}]"),
                    format!(
                        "{bound} N·m exceeds the leader motor's limit of {limit} N·m (leader_device.torque_limit)"
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The follower's path limits and tolerance, in SI.
    pub fn params(&self) -> AlignParams {
        AlignParams {
            speed: self.speed_deg_s.to_radians(),
            acceleration: self.acceleration_deg_s2.to_radians(),
            tolerance: self.tolerance_deg.to_radians(),
        }
    }

    /// The leader's spring.
    pub fn spring(&self) -> HoldSpring<3> {
        let v = |a: [f64; 3]| JointVector::<3>::from(a);
        HoldSpring {
            stiffness: v(self.leader_stiffness),
            damping: v(self.leader_damping),
            max_torque: v(self.leader_max_torque),
        }
    }
}
