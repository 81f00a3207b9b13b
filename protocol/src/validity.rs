//! Data validity (000 §4.1): every variable is checked against configured
//! ranges before it is sent and again when it is received.

use crate::message::{FollowerState, LeaderState, SchemeData};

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
}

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
    values: &[f64; 3],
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

    /// The scheme data: every value finite, energies and stiffnesses not
    /// negative, velocities within the velocity bound, sides in {−1, 0, 1}.
    fn scheme(&self, d: &SchemeData) -> Result<(), Violation> {
        let inf = f64::INFINITY;
        Self::symmetric("scheme.velocity", &d.velocity, self.velocity_max)?;
        within("scheme.wave", &d.wave, |_| -inf, |_| inf)?;
        within("scheme.wave_energy", &d.wave_energy, |_| 0.0, |_| inf)?;
        within("scheme.energy_in", &[d.energy_in; 3], |_| 0.0, |_| inf)?;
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
        self.scheme(&s.scheme)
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
        self.scheme(&s.scheme)
    }
}
