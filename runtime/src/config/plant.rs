//! The range checks of the simulated plant (`[plant]`): the arm, the base
//! drive, the sensors, the cylinders, valves and seals.

use super::{model, Checker, ConfigError, SimConfig};

impl SimConfig {
    /// `follower.safety.stuck_identical_samples` holds only for transducers whose
    /// noise is at least one ADC count: refuse it on a quieter simulated one,
    /// where a steady pressure reads one count for long and would fault.
    fn check_stuck_rule(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        let s = &self.plant.pressure_sensor;
        let n = self.follower.safety.stuck_identical_samples;
        let count = s.resolution();
        let quiet = if count > 0.0 {
            s.noise_std < count
        } else {
            s.noise_std <= 0.0
        };
        if n > 0 && quiet {
            return Err(c.invalid(
                "follower.safety.stuck_identical_samples",
                format!(
                    "{n} samples assumes transducer noise of at least one ADC count, but \
                     plant.pressure_sensor.noise_std = {} Pa is below one count ({count:.0} Pa): \
                     set follower.safety.stuck_identical_samples = 0",
                    s.noise_std
                ),
            ));
        }
        Ok(())
    }

    pub(super) fn validate_plant(&self, c: &Checker<'_>) -> Result<(), ConfigError> {
        let p = &self.plant;
        model::validate_arm(c, "plant.arm", &p.arm)?;
        for (k, v, lo, hi) in [
            ("plant.tool_length", p.tool_length, 0.01, 10.0),
            ("plant.base.torque_limit", p.base.torque_limit, 1.0, 1e5),
            ("plant.base.time_constant", p.base.time_constant, 1e-5, 1.0),
            ("plant.base.coulomb", p.base.coulomb, 0.0, 1e4),
            (
                "plant.base.stiction.static_friction",
                p.base.stiction.static_friction,
                p.base.coulomb,
                1e4,
            ),
            (
                "plant.base.stiction.stribeck_velocity",
                p.base.stiction.stribeck_velocity,
                1e-5,
                10.0,
            ),
            (
                "plant.encoder.noise_std_deg",
                p.encoder.noise_std.to_degrees(),
                0.0,
                5.0,
            ),
            (
                "plant.pressure_sensor.range",
                p.pressure_sensor.range,
                1e5,
                1e9,
            ),
            (
                "plant.pressure_sensor.bits",
                f64::from(p.pressure_sensor.bits),
                0.0,
                24.0,
            ),
            (
                "plant.pressure_sensor.noise_std",
                p.pressure_sensor.noise_std,
                0.0,
                1e7,
            ),
            (
                "plant.pressure_sensor.time_constant",
                p.pressure_sensor.time_constant,
                0.0,
                0.1,
            ),
            ("plant.substeps", p.substeps as f64, 1.0, 100.0),
        ] {
            c.range(k, v, lo, hi)?;
        }
        c.all("plant.joint_damping", &p.joint_damping, 0.0, 1e5)?;
        self.check_stuck_rule(c)?;
        model::validate_cylinders(c, "plant.cylinders", &p.cylinders)?;
        for (i, (v, s)) in p.valves.iter().zip(&p.seals).enumerate() {
            let key = |k: &str| format!("plant.valves[{i}].{k}");
            c.range(
                &key("natural_frequency_hz"),
                v.natural_frequency_hz,
                0.0,
                1000.0,
            )?;
            c.range(&key("damping_ratio"), v.damping_ratio, 0.1, 2.0)?;
            c.range(&key("deadband"), v.deadband, 0.0, 0.3)?;
            c.range(&key("null_bias"), v.null_bias, -0.1, 0.1)?;
            c.range(&key("hysteresis"), v.hysteresis, 0.0, 0.2)?;
            c.range(&key("flow_limit"), v.flow_limit, 0.5, 5.0)?;
            let fc = p.cylinders[i].coulomb_friction;
            c.range(
                &format!("plant.seals[{i}].static_friction"),
                s.static_friction,
                fc,
                1e6,
            )?;
            c.range(
                &format!("plant.seals[{i}].stribeck_velocity"),
                s.stribeck_velocity,
                1e-6,
                10.0,
            )?;
        }
        Ok(())
    }
}
