//! `[gains]`: the bounds within which `POST /gains` may move the
//! force-reflection gain and the leader's target impedance at run time, and
//! the ramp time of a change (`PROTOCOL.md` §10). Each daemon reads its own
//! file: the leader refuses a request outside its bounds, the follower a
//! proposal outside its own; both must configure the same `ramp_ms`.

use super::{Checker, ConfigError, LeaderConfig};
use serde::{Deserialize, Serialize};
use teleop_protocol::message::{Gains, GAIN_KEYS};

/// Bounds per joint (SI, as `[leader]`) and the ramp time. A bound not
/// given is derived from the configured `[leader]` value ([`GainsConfig::resolve`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GainsConfig {
    /// Duration of the ramp from the old values to the new (ms), 50 ..= 60000.
    pub ramp_ms: u32,
    /// Least `leader.force_gain` per joint, 0 ..= 1; default a tenth of it.
    pub min_force_gain: Option<[f64; 3]>,
    /// Largest `leader.force_gain`, 0 ..= 1; default `leader.force_gain`.
    pub max_force_gain: Option<[f64; 3]>,
    /// Least `leader.target_inertia` (kg·m²), 1e-4 ..= 100; default it.
    pub min_target_inertia: Option<[f64; 3]>,
    /// Largest `leader.target_inertia` (kg·m²), 1e-4 ..= 100; default four times it.
    pub max_target_inertia: Option<[f64; 3]>,
    /// Least `leader.target_damping` (N·m·s/rad), 0 ..= 1000; default it.
    pub min_target_damping: Option<[f64; 3]>,
    /// Largest `leader.target_damping` (N·m·s/rad), 0 ..= 1000; default four times it.
    pub max_target_damping: Option<[f64; 3]>,
    /// Least `leader.target_stiffness` (N·m/rad), 0 ..= 1000; default 0.
    pub min_target_stiffness: Option<[f64; 3]>,
    /// Largest `leader.target_stiffness` (N·m/rad), 0 ..= 1000; default
    /// four times it.
    pub max_target_stiffness: Option<[f64; 3]>,
}

impl Default for GainsConfig {
    /// A ramp of 1 s (at 1 kHz a thousand steps, each a thousandth of the
    /// change), and bounds derived from `[leader]` that move it only the way
    /// that keeps its stability margins: `k_f` down to a tenth (not up:
    /// eq 38's `J_d > k_f ρ J_n,max` and the contact damping
    /// `B_d ≥ k_f K_c T_d` of `[leader]` were derived at the configured
    /// `k_f`), `J_d` and `B_d` up to four times, `K` from 0 to four times. A
    /// user who wants a larger `k_f` sets `max_force_gain` and raises
    /// `min_target_damping` with it; the reflected-inertia condition is
    /// checked at the box's worst corner when the follower is built.
    fn default() -> Self {
        Self {
            ramp_ms: 1000,
            min_force_gain: None,
            max_force_gain: None,
            min_target_inertia: None,
            max_target_inertia: None,
            min_target_damping: None,
            max_target_damping: None,
            min_target_stiffness: None,
            max_target_stiffness: None,
        }
    }
}

/// The bounds in effect: given or derived ([`GainsConfig::resolve`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainBounds {
    /// Ramp duration (ms).
    pub ramp_ms: u32,
    /// Least values.
    pub min: Gains,
    /// Largest values.
    pub max: Gains,
}

/// A value outside its bounds (`POST /gains` shows the range).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutOfBounds {
    /// Which field ([`GAIN_KEYS`] index).
    pub key: u8,
    /// Joint index.
    pub joint: u8,
    /// The value asked for.
    pub value: f64,
    /// Least allowed.
    pub min: f64,
    /// Largest allowed.
    pub max: f64,
}

impl core::fmt::Display for OutOfBounds {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let key = GAIN_KEYS.get(usize::from(self.key)).copied().unwrap_or("?");
        write!(
            f,
            "`{key}`[{}] = {} is outside the bounds of [gains]; allowed {} ..= {}",
            self.joint, self.value, self.min, self.max
        )
    }
}

/// The static ranges of each field, those `[leader]` checks.
const RANGES: [(f64, f64); 4] = [(0.0, 1.0), (1e-4, 100.0), (0.0, 1000.0), (0.0, 1000.0)];

impl GainBounds {
    /// The first value of `g` (in [`GAIN_KEYS`] order, then joints) that is
    /// not finite or outside the bounds.
    ///
    /// # Errors
    /// That value, with its range.
    pub fn check(&self, g: &Gains) -> Result<(), OutOfBounds> {
        let fields = g
            .fields()
            .into_iter()
            .zip(self.min.fields())
            .zip(self.max.fields());
        for (k, ((v, lo), hi)) in fields.enumerate() {
            for j in 0..3 {
                if !(v[j] >= lo[j] && v[j] <= hi[j]) {
                    return Err(OutOfBounds {
                        key: k as u8,
                        joint: j as u8,
                        value: v[j],
                        min: lo[j],
                        max: hi[j],
                    });
                }
            }
        }
        Ok(())
    }
}

fn scaled(a: [f64; 3], k: f64) -> [f64; 3] {
    a.map(|x| x * k)
}

impl GainsConfig {
    /// The bounds in effect for the configured `leader` values: each bound
    /// given, or derived as [`GainsConfig::default`] says.
    pub fn resolve(&self, leader: &LeaderConfig) -> GainBounds {
        let l = leader;
        GainBounds {
            ramp_ms: self.ramp_ms,
            min: Gains {
                force_gain: self.min_force_gain.unwrap_or(scaled(l.force_gain, 0.1)),
                target_inertia: self.min_target_inertia.unwrap_or(l.target_inertia),
                target_damping: self.min_target_damping.unwrap_or(l.target_damping),
                target_stiffness: self.min_target_stiffness.unwrap_or([0.0; 3]),
            },
            max: Gains {
                force_gain: self.max_force_gain.unwrap_or(l.force_gain),
                target_inertia: self
                    .max_target_inertia
                    .unwrap_or(scaled(l.target_inertia, 4.0)),
                target_damping: self
                    .max_target_damping
                    .unwrap_or(scaled(l.target_damping, 4.0)),
                target_stiffness: self
                    .max_target_stiffness
                    .unwrap_or(scaled(l.target_stiffness, 4.0)),
            },
        }
    }

    /// Check the bounds' own ranges, `min ≤ max`, and that the configured
    /// `[leader]` values lie within them; `positive_gain`: the scheme
    /// divides by `k_f`, so its least must be above 0.
    ///
    /// # Errors
    /// [`ConfigError`] naming the key.
    pub fn validate(
        &self,
        c: &Checker<'_>,
        leader: &LeaderConfig,
        positive_gain: bool,
    ) -> Result<(), ConfigError> {
        c.range("gains.ramp_ms", f64::from(self.ramp_ms), 50.0, 60000.0)?;
        let b = self.resolve(leader);
        let fields = b.min.fields().into_iter().zip(b.max.fields()).zip(&RANGES);
        for (k, ((lo, hi), &(a, z))) in fields.enumerate() {
            let field = &GAIN_KEYS[k]["leader.".len()..];
            c.all(&format!("gains.min_{field}"), lo, a, z)?;
            c.all(&format!("gains.max_{field}"), hi, a, z)?;
            if let Some(j) = (0..3).find(|&j| lo[j] > hi[j]) {
                return Err(c.invalid(
                    &format!("gains.min_{field}[{j}]"),
                    format!("{} is above gains.max_{field}[{j}] = {}", lo[j], hi[j]),
                ));
            }
        }
        if positive_gain {
            if let Some(j) = (0..3).find(|&j| b.min.force_gain[j] <= 0.0) {
                return Err(c.invalid(
                    &format!("gains.min_force_gain[{j}]"),
                    "this scheme scales the channel's torques by k_f: the least must be > 0",
                ));
            }
        }
        let configured = Gains {
            force_gain: leader.force_gain,
            target_inertia: leader.target_inertia,
            target_damping: leader.target_damping,
            target_stiffness: leader.target_stiffness,
        };
        if let Err(e) = b.check(&configured) {
            let key = GAIN_KEYS[usize::from(e.key)];
            let field = &key["leader.".len()..];
            return Err(c.invalid(
                &format!("{key}[{}]", e.joint),
                format!(
                    "{} is outside [gains]' bounds {} ..= {} (gains.min_{field}, gains.max_{field}): a session starts with the configured values, so they must be within them",
                    e.value, e.min, e.max
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn defaults() -> Gains {
        let l = LeaderConfig::default();
        Gains {
            force_gain: l.force_gain,
            target_inertia: l.target_inertia,
            target_damping: l.target_damping,
            target_stiffness: l.target_stiffness,
        }
    }

    #[test]
    fn derived_bounds_hold_the_leader_and_refuse_outside_with_the_range() {
        let c = Checker { file: "<test>" };
        let cfg = GainsConfig::default();
        cfg.validate(&c, &LeaderConfig::default(), true).unwrap();
        let b = cfg.resolve(&LeaderConfig::default());
        assert_eq!(b.min.force_gain, [0.002; 3]);
        assert_eq!(b.max.target_damping, [8.0, 140.0, 32.0]);
        assert_eq!(b.check(&defaults()), Ok(()));
        let mut g = defaults();
        g.force_gain[1] = 0.05;
        let e = b.check(&g).unwrap_err();
        assert_eq!((e.key, e.joint, e.min, e.max), (0, 1, 0.002, 0.02));
        assert_eq!(
            e.to_string(),
            "`leader.force_gain`[1] = 0.05 is outside the bounds of [gains]; allowed 0.002 ..= 0.02"
        );
        let mut g = defaults();
        g.target_damping[2] = f64::NAN;
        assert_eq!(b.check(&g).unwrap_err().key, 2);
    }

    #[test]
    fn the_checker_names_reversed_bounds_and_a_configured_value_outside() {
        let c = Checker { file: "<test>" };
        let l = LeaderConfig::default();
        let b = GainsConfig {
            min_target_stiffness: Some([3.0; 3]),
            ..GainsConfig::default()
        };
        let e = b.validate(&c, &l, false).unwrap_err();
        assert!(
            e.to_string().contains("gains.min_target_stiffness[0]"),
            "{e}"
        );
        let b = GainsConfig {
            max_force_gain: Some([0.01; 3]),
            min_force_gain: Some([0.001; 3]),
            ..GainsConfig::default()
        };
        let e = b.validate(&c, &l, false).unwrap_err();
        assert!(e.to_string().contains("leader.force_gain[0]"), "{e}");
        assert!(e.to_string().contains("gains.max_force_gain"), "{e}");
        let b = GainsConfig {
            min_force_gain: Some([0.0; 3]),
            ..GainsConfig::default()
        };
        b.validate(&c, &l, false).unwrap();
        assert!(b.validate(&c, &l, true).is_err());
        let b = GainsConfig {
            ramp_ms: 10,
            ..GainsConfig::default()
        };
        let e = b.validate(&c, &l, false).unwrap_err();
        assert!(e.to_string().contains("gains.ramp_ms"), "{e}");
    }
}
