//! `[nominal]`: the model the controllers use, apart from the true plant of
//! `[plant]`, and its range checks.

use super::{Checker, ConfigError};
use serde::{Deserialize, Serialize};
use teleop_control::arm::ArmParams;
use teleop_control::hydraulic::CylinderParams;
use teleop_sim::HydraulicArmParams;

/// What an integrator would have identified of both arms: the follower's
/// link masses, centres of mass, lengths, base inertia and joint damping,
/// per cylinder its valve flow gain, areas, supply pressure and bulk modulus;
/// the leader device's inertia and damping. The controllers see only this.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NominalConfig {
    /// Rigid-body mass properties of the follower arm.
    pub arm: ArmParams,
    /// Viscous joint (bearing) damping per joint (N·m·s/rad).
    pub joint_damping: [f64; 3],
    /// Link-2 and end-effector cylinders with their valves.
    pub cylinders: [CylinderParams; 2],
    /// Leader device joint inertia (kg·m²).
    pub leader_inertia: [f64; 3],
    /// Leader device viscous damping (N·m·s/rad).
    pub leader_damping: [f64; 3],
}

impl Default for NominalConfig {
    /// The follower's datasheet values
    /// ([`HydraulicArmParams::datasheet`]); the leader's catalogue inertia
    /// and damping, 13 % and 23 % below the true device's.
    fn default() -> Self {
        let d = HydraulicArmParams::datasheet();
        Self {
            arm: d.arm,
            joint_damping: d.joint_damping,
            cylinders: d.cylinders,
            leader_inertia: [0.026, 0.022, 0.0104],
            leader_damping: [0.062, 0.062, 0.038],
        }
    }
}

/// Range checks of one arm's mass properties under `prefix` (`plant.arm`, `nominal.arm`).
pub(super) fn validate_arm(
    c: &Checker<'_>,
    prefix: &str,
    a: &ArmParams,
) -> Result<(), ConfigError> {
    for (k, v, lo, hi) in [
        ("base_inertia", a.base_inertia, 1e-3, 1e4),
        ("link2_length", a.link2_length, 0.05, 10.0),
        ("link2_com", a.link2_com, 0.0, 10.0),
        ("link2_mass", a.link2_mass, 0.1, 1e4),
        ("ee_com", a.ee_com, 0.0, 10.0),
        ("ee_mass", a.ee_mass, 0.1, 1e4),
        ("ee_length", a.ee_length, 0.01, 10.0),
    ] {
        c.range(&format!("{prefix}.{k}"), v, lo, hi)?;
    }
    Ok(())
}

/// Physical checks of cylinders under `prefix` (`plant.cylinders`, `nominal.cylinders`).
pub(super) fn validate_cylinders(
    c: &Checker<'_>,
    prefix: &str,
    cylinders: &[CylinderParams; 2],
) -> Result<(), ConfigError> {
    for (i, cyl) in cylinders.iter().enumerate() {
        cyl.validate().map_err(|field| {
            c.invalid(&format!("{prefix}[{i}].{field}"), "physically meaningless value (must be positive; annulus < piston; tank < supply; joint_min < joint_max; mount angle within (0, 180) deg)")
        })?;
        c.range(
            &format!("{prefix}[{i}].valve_time_constant"),
            cyl.valve_time_constant,
            1e-4,
            0.1,
        )?;
    }
    Ok(())
}

impl NominalConfig {
    /// Check every value against its range.
    ///
    /// # Errors
    /// [`ConfigError`] naming the first bad key.
    pub fn validate(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        validate_arm(c, "nominal.arm", &self.arm)?;
        c.all("nominal.joint_damping", &self.joint_damping, 0.0, 1e5)?;
        validate_cylinders(c, "nominal.cylinders", &self.cylinders)?;
        c.all("nominal.leader_inertia", &self.leader_inertia, 1e-5, 10.0)?;
        c.all("nominal.leader_damping", &self.leader_damping, 0.0, 100.0)
    }
}
