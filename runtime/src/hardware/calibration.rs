//! Per-joint calibration of a hardware driver's raw values (`HARDWARE.md`
//! §4): encoder counts → joint angle, SI command → driver units, with the
//! joint's range, direction and the command's saturation. A TOML file with
//! one `[[joint]]` table per joint, written by `teleop calibrate`.

use crate::config::{Checker, ConfigError};
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use std::path::Path;

/// Joints of either side.
pub const JOINTS: usize = 3;

/// Counts per revolution of the default calibration (a 20-bit encoder).
pub const DEFAULT_COUNTS_PER_REV: f64 = 1_048_576.0;

/// One joint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointCalibration {
    /// Encoder counts per joint revolution (after any gearbox), > 0.
    pub counts_per_rev: f64,
    /// Raw count at the joint's zero angle.
    pub zero_offset: i64,
    /// `1` or `-1`: the joint's positive sense against the driver's, for both
    /// the encoder and the actuator (a joint mounted mirrored, the commonest
    /// set-up mistake, is `-1`).
    pub direction: i8,
    /// Lowest angle the joint can be at (deg); a first reading below it is
    /// a wrapped encoder and the joint is refused.
    pub min_deg: f64,
    /// Highest angle (deg).
    pub max_deg: f64,
    /// Driver units per N·m (motor torque) or per unit of normalised spool
    /// command (a valve), ≠ 0; negative for an actuator reversed on its own.
    pub command_scale: f64,
    /// Saturation of the command (driver units), > 0.
    pub command_limit: f64,
}

/// A side's calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// Per joint.
    pub joints: [JointCalibration; JOINTS],
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    joint: Vec<JointCalibration>,
}

impl Calibration {
    /// The default: a 20-bit encoder zeroed at the joint's zero, no
    /// reversal, commands in SI units (`scale` 1) saturated at `limit`
    /// per joint, ranges `min_deg ..= max_deg`.
    pub fn identity(min_deg: [f64; JOINTS], max_deg: [f64; JOINTS], limit: [f64; JOINTS]) -> Self {
        Self {
            joints: [0, 1, 2].map(|j| JointCalibration {
                counts_per_rev: DEFAULT_COUNTS_PER_REV,
                zero_offset: 0,
                direction: 1,
                min_deg: min_deg[j],
                max_deg: max_deg[j],
                command_scale: 1.0,
                command_limit: limit[j],
            }),
        }
    }

    /// Parse and check a calibration file's text; `file` names it in errors.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file and the key.
    pub fn parse(text: &str, file: &str) -> Result<Self, ConfigError> {
        let f: File = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.into(),
            message: e.to_string(),
        })?;
        let c = Checker { file };
        let joints: [JointCalibration; JOINTS] = f.joint.try_into().map_err(|v: Vec<_>| {
            c.invalid(
                "joint",
                format!("{} [[joint]] tables, expected {JOINTS}", v.len()),
            )
        })?;
        for (j, k) in joints.iter().enumerate() {
            let key = |name: &str| format!("joint[{j}].{name}");
            c.range(&key("counts_per_rev"), k.counts_per_rev, 1.0, 1e12)?;
            if k.direction != 1 && k.direction != -1 {
                return Err(c.invalid(&key("direction"), "must be 1 or -1"));
            }
            c.range(&key("min_deg"), k.min_deg, -3600.0, 3600.0)?;
            c.range(&key("max_deg"), k.max_deg, k.min_deg, 3600.0)?;
            if !(k.command_scale.is_finite() && k.command_scale != 0.0) {
                return Err(c.invalid(&key("command_scale"), "must be finite and non-zero"));
            }
            c.range(&key("command_limit"), k.command_limit, 1e-12, 1e12)?;
        }
        Ok(Self { joints })
    }

    /// Load a calibration file.
    ///
    /// # Errors
    /// [`ConfigError`] if it cannot be read or is invalid.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Parse {
            file: file.clone(),
            message: e.to_string(),
        })?;
        Self::parse(&text, &file)
    }

    /// As TOML text, for [`Calibration::parse`].
    pub fn to_toml(&self) -> String {
        let f = File {
            joint: self.joints.to_vec(),
        };
        toml::to_string(&f).unwrap_or_default()
    }

    /// Joint `j`'s angle (rad) for a raw count.
    pub fn angle(&self, j: usize, counts: i64) -> f64 {
        let k = &self.joints[j];
        // In i128: a driver's count far from the offset cannot overflow.
        let from_zero = i128::from(counts) - i128::from(k.zero_offset);
        f64::from(k.direction) * from_zero as f64 * TAU / k.counts_per_rev
    }

    /// The raw count joint `j` reads at `angle` (rad): the inverse of
    /// [`Calibration::angle`], to one count.
    pub fn counts(&self, j: usize, angle: f64) -> i64 {
        let k = &self.joints[j];
        k.zero_offset + (f64::from(k.direction) * angle * k.counts_per_rev / TAU).round() as i64
    }

    /// Whether `angle` (rad) is within joint `j`'s range.
    pub fn in_range(&self, j: usize, angle: f64) -> bool {
        let k = &self.joints[j];
        (k.min_deg.to_radians()..=k.max_deg.to_radians()).contains(&angle)
    }

    /// Whether two consecutive raw counts of joint `j` jump by more than
    /// half a revolution (a single-turn encoder wrapping).
    pub fn jumps(&self, j: usize, before: i64, now: i64) -> bool {
        // In i128: a jump from one end of `i64` to the other is a jump,
        // not a wrap to a small difference.
        (i128::from(now) - i128::from(before)).unsigned_abs() as f64
            > 0.5 * self.joints[j].counts_per_rev
    }

    /// Joint `j`'s command in driver units for `si` (N·m or normalised
    /// spool): direction, scale, then saturation.
    pub fn command(&self, j: usize, si: f64) -> f64 {
        let k = &self.joints[j];
        (f64::from(k.direction) * si * k.command_scale).clamp(-k.command_limit, k.command_limit)
    }

    /// This calibration with the zero offsets that make the raw `counts`
    /// read the pose `pose` (rad) (`teleop calibrate`).
    pub fn zeroed_at(&self, counts: [i64; JOINTS], pose: [f64; JOINTS]) -> Self {
        let mut c = *self;
        for j in 0..JOINTS {
            c.joints[j].zero_offset = 0;
            c.joints[j].zero_offset = counts[j] - c.counts(j, pose[j]);
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cal() -> Calibration {
        Calibration::identity([-200.0; 3], [200.0; 3], [10.0; 3])
    }

    #[test]
    fn a_reversed_joint_reads_and_drives_the_other_way() {
        let mut c = cal();
        c.joints[1].direction = -1;
        let n = c.counts(1, 0.3);
        assert!(n < 0, "a mirrored encoder counts down: {n}");
        assert!((c.angle(1, n) - 0.3).abs() < 1e-5);
        assert_eq!(c.command(1, 2.0), -2.0);
        assert_eq!(c.command(0, 2.0), 2.0);
        assert_eq!(c.command(0, 50.0), 10.0, "saturated");
    }

    #[test]
    fn zeroing_at_a_held_pose_and_the_file_round_trip() {
        let c = cal().zeroed_at([1000, -7, 123_456], [0.0, 0.5, -0.25]);
        assert!((c.angle(0, 1000)).abs() < 1e-12);
        assert!((c.angle(1, -7) - 0.5).abs() < 1e-5);
        assert!((c.angle(2, 123_456) + 0.25).abs() < 1e-5);
        let back = Calibration::parse(&c.to_toml(), "<t>").unwrap();
        assert_eq!(back, c);
        let bad = c.to_toml().replacen("direction = 1", "direction = 2", 1);
        let e = Calibration::parse(&bad, "<t>").unwrap_err().to_string();
        assert!(e.contains("joint[0].direction"), "{e}");
    }

    #[test]
    fn a_wrap_is_seen() {
        let c = cal();
        let one_rev = DEFAULT_COUNTS_PER_REV as i64;
        assert!(!c.in_range(0, c.angle(0, c.counts(0, 0.1) + one_rev)));
        assert!(c.jumps(0, 10, 10 + one_rev - 5));
        assert!(!c.jumps(0, 10, 2000));
        // A driver's counts from one end of i64 to the other: a jump (the
        // difference wrapped to 1 in i64), and no overflow panic.
        assert!(c.jumps(0, i64::MAX, i64::MIN));
        assert!(c.angle(0, i64::MIN).is_finite());
    }
}
