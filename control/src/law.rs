//! The follower's choice of tracking law and reaction-torque estimate: TSMCSPO
//! (000) and the two baselines it is compared against in the same run.
//!
//! * [`ControllerKind::Tsmcspo`]: terminal sliding mode on the SPO's
//!   estimates (eqs 39-44 of 000, [`crate::tsmc`]).
//! * [`ControllerKind::Smcspo`]: the same with a linear sliding surface and
//!   reaching law (`r = 1`: `ŝ = ê̇ + β ê`, `−η3 ŝ`), i.e. SMC with the SPO
//!   without the terminal term.
//! * [`ControllerKind::Pd`]: `T = K_p (x_m − θ) + K_d (ẋ_m − x̂2) + G_n(θ)`,
//!   PD with nominal gravity compensation. It uses the SPO's velocity `x̂2` so
//!   that the comparison isolates the law, not the differentiator.
//!
//! Whatever the law, the SPO runs (it supplies `x̂2`, and `ψ̂` for the SPO
//! estimate), fed with the control actually applied.

use crate::error::{check_range, ControlError};
use crate::JointVector;

/// Which tracking law the follower runs (`follower.controller`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ControllerKind {
    /// Terminal sliding mode control with the sliding perturbation observer (000).
    #[default]
    Tsmcspo,
    /// Sliding mode control with the SPO, without the terminal term.
    Smcspo,
    /// PD with nominal gravity compensation.
    Pd,
}

/// Which reaction-torque estimate the follower reflects and feeds forward
/// (`follower.estimator`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum EstimatorKind {
    /// `τ̂_e = −J_n ψ̂` from the SPO's perturbation (eqs 45-48 of 000, [`crate::reaction`]).
    #[default]
    Spo,
    /// The classical sensorless estimate: actuator torque (chamber pressures ×
    /// areas × moment arm; the base drive's torque) minus nominal gravity,
    /// `τ̂_e = T_act − G_n(θ)`. Inertia and friction are left in it on
    /// purpose: that is the estimate a pressure-sensing arm gets without a
    /// model of its dynamics, and the baseline the SPO's claim is about.
    Pressure,
}

macro_rules! names {
    ($t:ty, $($v:ident => $s:literal),+) => {
        impl $t {
            /// Every choice, in order.
            pub const ALL: &'static [Self] = &[$(Self::$v),+];

            /// The configuration and command-line name.
            pub fn name(self) -> &'static str {
                match self { $(Self::$v => $s),+ }
            }
        }

        impl core::fmt::Display for $t {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl core::str::FromStr for $t {
            type Err = String;

            fn from_str(s: &str) -> Result<Self, String> {
                Self::ALL
                    .iter()
                    .copied()
                    .find(|v| v.name() == s)
                    .ok_or_else(|| format!("unknown choice {s:?}; use one of {}", [$($s),+].join(", ")))
            }
        }
    };
}
names!(ControllerKind, Tsmcspo => "tsmcspo", Smcspo => "smcspo", Pd => "pd");
names!(EstimatorKind, Spo => "spo", Pressure => "pressure");

/// Gains of the PD baseline, set as a closed-loop bandwidth on the nominal
/// inertia: `K_p = J_n ω²`, `K_d = 2 ζ J_n ω` (a critically damped pair of
/// poles at `−ω` for `ζ = 1` on the nominal joint).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdGains<const N: usize> {
    /// Closed-loop bandwidth `ω` per joint (rad/s), > 0.
    pub bandwidth: JointVector<N>,
    /// Damping ratio `ζ`, > 0.
    pub damping_ratio: f64,
}

impl<const N: usize> PdGains<N> {
    /// Check ranges.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for the first gain out of range.
    pub fn validate(&self) -> Result<(), ControlError> {
        for j in 0..N {
            check_range(j, "pd.bandwidth", self.bandwidth[j], 1e-3, 1e4)?;
        }
        check_range(0, "pd.damping_ratio", self.damping_ratio, 1e-3, 100.0).map(|_| ())
    }

    /// `(K_p, K_d)` of joint `j` for nominal inertia `inertia` (kg·m²):
    /// N·m/rad and N·m·s/rad.
    pub fn gains(&self, j: usize, inertia: f64) -> (f64, f64) {
        let w = self.bandwidth[j];
        (inertia * w * w, 2.0 * self.damping_ratio * inertia * w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;

    #[test]
    fn names_round_trip_and_unknown_names_list_the_choices() {
        for &c in ControllerKind::ALL {
            assert_eq!(c.name().parse::<ControllerKind>().unwrap(), c);
        }
        for &e in EstimatorKind::ALL {
            assert_eq!(e.to_string().parse::<EstimatorKind>().unwrap(), e);
        }
        let e = "lqr".parse::<ControllerKind>().unwrap_err();
        assert!(e.contains("tsmcspo, smcspo, pd"), "{e}");
    }

    /// `K_p = J ω²`, `K_d = 2ζJω` put both poles of `J θ̈ = −K_p θ − K_d θ̇`
    /// at `−ω` for `ζ = 1`: the characteristic polynomial is `(p + ω)²`.
    #[test]
    fn pd_gains_place_a_double_pole_at_the_bandwidth() {
        let g = PdGains::<1> {
            bandwidth: Vector1::new(30.0),
            damping_ratio: 1.0,
        };
        let j = 4.0;
        let (kp, kd) = g.gains(0, j);
        assert!((kp / j - 900.0).abs() < 1e-9 && (kd / j - 60.0).abs() < 1e-9);
        assert!(PdGains::<1> {
            bandwidth: Vector1::new(0.0),
            damping_ratio: 1.0
        }
        .validate()
        .is_err());
    }
}
