//! Data validity (000 §4.1): every variable is checked against configured
//! ranges before it is sent and again when it is received.

use crate::message::{
    CartesianFollowerState, CartesianLeaderState, FollowerState, LeaderState, SchemeData,
};

/// Allowed ranges (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Lowest joint angle per joint (rad).
    pub position_min: [f64; 3],
    /// Highest joint angle per joint (rad).
    pub position_max: [f64; 3],
    /// Largest |velocity| (rad/s).
    pub velocity_max: f64,
    /// Largest |operator torque| (N·m).
    pub operator_torque_max: f64,
    /// Largest |reaction torque| (N·m).
    pub reaction_torque_max: f64,
    /// Largest |perturbation| (rad/s²).
    pub perturbation_max: f64,
    /// Largest rate (W) at which the scheme's energies (`wave_energy`,
    /// `energy_in`) can grow: a state's energies are at most this times its
    /// sender's clock (`time_us`) plus one second. Energies only grow, so a
    /// garbage value (1e300, say) would otherwise be held for the session
    /// and blind the partner's passivity observer.
    pub energy_rate_max: f64,
    /// The ranges of the 6-DOF system's states (`PROTOCOL.md` §2.2).
    pub cartesian: CartesianLimits,
}

/// Allowed ranges of the 6-DOF system's states (SI, `PROTOCOL.md` §2.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CartesianLimits {
    /// Lowest angle of each follower joint (rad).
    pub joint_min: [f64; 6],
    /// Highest angle of each follower joint (rad).
    pub joint_max: [f64; 6],
    /// Largest |angle| of a leader motor (rad).
    pub master_joint_max: f64,
    /// Largest |component| of the handle's position (m).
    pub position_max: f64,
    /// Largest |v| component of the handle's twist (m/s).
    pub linear_speed_max: f64,
    /// Largest |ω| component of the handle's twist (rad/s).
    pub angular_speed_max: f64,
    /// Largest |component| of the wrench (N, N·m).
    pub wrench_max: f64,
    /// Largest |τ̂_e| (N·m).
    pub reaction_torque_max: f64,
}

impl Default for CartesianLimits {
    /// Joints within ±π, motors within ±4π, the handle within 2 m of the
    /// master's base, 5 m/s, 50 rad/s, 2000 N or N·m, 2000 N·m.
    fn default() -> Self {
        let pi = core::f64::consts::PI;
        Self {
            joint_min: [-pi; 6],
            joint_max: [pi; 6],
            master_joint_max: 4.0 * pi,
            position_max: 2.0,
            linear_speed_max: 5.0,
            angular_speed_max: 50.0,
            wrench_max: 2000.0,
            reaction_torque_max: 2000.0,
        }
    }
}

/// Largest deviation of the orientation quaternion's norm from 1.
pub const QUATERNION_TOLERANCE: f64 = 1e-6;

/// Which variable broke its range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Violation {
    /// Variable name (`positions`, `velocities`, …).
    pub variable: &'static str,
    /// Joint index.
    pub joint: usize,
    /// Value (SI).
    pub value: f64,
}

impl core::fmt::Display for Violation {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "{}[{}] = {} is non-finite or out of range",
            self.variable, self.joint, self.value
        )
    }
}

fn within(
    variable: &'static str,
    values: &[f64],
    lo: impl Fn(usize) -> f64,
    hi: impl Fn(usize) -> f64,
) -> Result<(), Violation> {
    for (joint, &value) in values.iter().enumerate() {
        if !(value.is_finite() && value >= lo(joint) && value <= hi(joint)) {
            return Err(Violation {
                variable,
                joint,
                value,
            });
        }
    }
    Ok(())
}

impl Limits {
    fn positions(&self, p: &[f64; 3]) -> Result<(), Violation> {
        within(
            "positions",
            p,
            |j| self.position_min[j],
            |j| self.position_max[j],
        )
    }

    fn symmetric(variable: &'static str, v: &[f64; 3], max: f64) -> Result<(), Violation> {
        within(variable, v, |_| -max, |_| max)
    }

    /// The scheme data of a state sent at `time_us` (µs, the sender's
    /// clock): every value finite, stiffnesses not negative, energies
    /// between 0 and what [`Limits::energy_rate_max`] allows by then,
    /// velocities within the velocity bound, sides in {−1, 0, 1}.
    fn scheme(&self, d: &SchemeData, time_us: u64) -> Result<(), Violation> {
        let inf = f64::INFINITY;
        let energy = self.energy_rate_max * (time_us as f64 * 1e-6 + 1.0);
        Self::symmetric("scheme.velocity", &d.velocity, self.velocity_max)?;
        within("scheme.wave", &d.wave, |_| -inf, |_| inf)?;
        within("scheme.wave_energy", &d.wave_energy, |_| 0.0, |_| energy)?;
        within("scheme.energy_in", &[d.energy_in; 3], |_| 0.0, |_| energy)?;
        within(
            "scheme.contact_stiffness",
            &d.contact_stiffness,
            |_| 0.0,
            |_| inf,
        )?;
        within(
            "scheme.contact_surface",
            &d.contact_surface,
            |_| -inf,
            |_| inf,
        )?;
        let side = d.contact_side.map(f64::from);
        within("scheme.contact_side", &side, |_| -1.0, |_| 1.0)
    }

    /// Check a leader state.
    ///
    /// # Errors
    /// The first variable out of range.
    pub fn check_leader(&self, s: &LeaderState) -> Result<(), Violation> {
        self.positions(&s.positions)?;
        Self::symmetric("velocities", &s.velocities, self.velocity_max)?;
        Self::symmetric(
            "operator_torque",
            &s.operator_torque,
            self.operator_torque_max,
        )?;
        self.scheme(&s.scheme, s.time_us)
    }

    /// Check a 6-DOF leader state: every value finite; position, twist and
    /// motor angles within their bounds; the orientation a unit quaternion
    /// (components within ±1, its norm, reported as `orientation_norm[0]`,
    /// within [`QUATERNION_TOLERANCE`] of 1).
    ///
    /// # Errors
    /// The first variable out of range.
    pub fn check_cartesian_leader(&self, s: &CartesianLeaderState) -> Result<(), Violation> {
        let c = &self.cartesian;
        within(
            "position",
            &s.position,
            |_| -c.position_max,
            |_| c.position_max,
        )?;
        within("orientation", &s.orientation, |_| -1.0, |_| 1.0)?;
        let norm = s.orientation.iter().map(|q| q * q).sum::<f64>().sqrt();
        within(
            "orientation_norm",
            &[norm],
            |_| 1.0 - QUATERNION_TOLERANCE,
            |_| 1.0 + QUATERNION_TOLERANCE,
        )?;
        within(
            "twist",
            &s.twist,
            |j| {
                -if j < 3 {
                    c.linear_speed_max
                } else {
                    c.angular_speed_max
                }
            },
            |j| {
                if j < 3 {
                    c.linear_speed_max
                } else {
                    c.angular_speed_max
                }
            },
        )?;
        within(
            "joints",
            &s.joints,
            |_| -c.master_joint_max,
            |_| c.master_joint_max,
        )
    }

    /// Check a 6-DOF follower state: every value finite; joints within
    /// their limits; wrench and `τ̂_e` within their bounds.
    ///
    /// # Errors
    /// The first variable out of range.
    pub fn check_cartesian_follower(&self, s: &CartesianFollowerState) -> Result<(), Violation> {
        let c = &self.cartesian;
        within("joints", &s.joints, |j| c.joint_min[j], |j| c.joint_max[j])?;
        within("wrench", &s.wrench, |_| -c.wrench_max, |_| c.wrench_max)?;
        within(
            "reaction_torque",
            &s.reaction_torque,
            |_| -c.reaction_torque_max,
            |_| c.reaction_torque_max,
        )
    }

    /// Check a follower state.
    ///
    /// # Errors
    /// The first variable out of range.
    pub fn check_follower(&self, s: &FollowerState) -> Result<(), Violation> {
        self.positions(&s.positions)?;
        Self::symmetric("perturbation", &s.perturbation, self.perturbation_max)?;
        Self::symmetric(
            "reaction_torque",
            &s.reaction_torque,
            self.reaction_torque_max,
        )?;
        self.scheme(&s.scheme, s.time_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits {
            position_min: [-1.0; 3],
            position_max: [1.0; 3],
            velocity_max: 5.0,
            operator_torque_max: 100.0,
            reaction_torque_max: 1000.0,
            perturbation_max: 1e4,
            energy_rate_max: 1e4,
            cartesian: CartesianLimits::default(),
        }
    }

    fn leader(time_us: u64, energy_in: f64) -> LeaderState {
        LeaderState {
            time_us,
            echo_time_us: 0,
            echo_delay_us: 0,
            positions: [0.0; 3],
            velocities: [0.0; 3],
            operator_torque: [0.0; 3],
            amplifiers: true,
            read: true,
            scheme: SchemeData {
                energy_in,
                ..SchemeData::default()
            },
        }
    }

    /// An energy no port could have put in by the sender's clock is out of
    /// range (it would be held for the session); what it could is not.
    #[test]
    fn energies_beyond_the_rate_times_the_senders_clock_are_refused() {
        let l = limits();
        // 10 s of the sender's clock: at most 1e4 W × 11 s.
        assert_eq!(l.check_leader(&leader(10_000_000, 1.0e5)), Ok(()));
        let v = l.check_leader(&leader(10_000_000, 1.2e5)).unwrap_err();
        assert_eq!(v.variable, "scheme.energy_in");
        assert!(l.check_leader(&leader(u64::MAX / 2, 1e300)).is_err());
        assert!(l.check_leader(&leader(0, -1e-9)).is_err());
    }
}
