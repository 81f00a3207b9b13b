//! Hydraulic cylinder parameters and the valve driver's force loop.
//!
//! The follower's TSMCSPO computes a joint torque (eq 44 with the mapping of
//! ERRATA 7). A servo valve does not produce torque: it meters flow. As in
//! every servo-hydraulic joint, the valve driver closes a force loop on the
//! cylinder's chamber-pressure transducers (part of the actuator, like a motor
//! amplifier's current sensor; they measure the piston's hydraulic force, not
//! what the tool touches: seal friction, gravity and inertia sit between them
//! and the environment). The contact torque is still estimated only by the SPO.
//!
//! Force dynamics of a single-rod cylinder with a critically lapped four-way
//! valve (spool `x_v ∈ [−1, 1]`, extension positive):
//! `Ḟ = β (A_a Q_a / V_a − A_b Q_b / V_b) − β (A_a²/V_a + A_b²/V_b) v_p = K_x x_v − k_h v_p`,
//! with orifice flows `Q = K_v x_v sqrt(Δp)`. The loop feedback-linearises this
//! to `Ḟ = ω_f (F_d − F)` on its nominal parameters.

use crate::arm::CylinderMount;

/// Physical parameters of one valve-controlled cylinder (SI).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderParams {
    /// Piston (cap side) area `A_a` (m²).
    pub piston_area: f64,
    /// Annulus (rod side) area `A_b` (m²).
    pub annulus_area: f64,
    /// Oil volume of each chamber at the end of stroke, hoses included (m³).
    pub dead_volume: f64,
    /// Supply pressure (Pa).
    pub supply_pressure: f64,
    /// Tank (return) pressure (Pa).
    pub tank_pressure: f64,
    /// Effective bulk modulus of the oil, hoses and entrained air (Pa).
    pub bulk_modulus: f64,
    /// Valve flow at full spool and rated pressure drop per land (m³/s).
    pub rated_flow: f64,
    /// Rated pressure drop per land (Pa).
    pub rated_pressure_drop: f64,
    /// Spool first-order time constant (s).
    pub valve_time_constant: f64,
    /// Internal (cross-piston) leakage coefficient (m³/(s·Pa)).
    pub leakage: f64,
    /// Coulomb seal friction (N).
    pub coulomb_friction: f64,
    /// Viscous piston friction (N·s/m).
    pub viscous_friction: f64,
    /// Mount geometry.
    pub mount: CylinderMount,
    /// Joint angle at which the piston is fully retracted (rad; `joint_min_deg` in files).
    #[serde(rename = "joint_min_deg", with = "crate::units::degrees")]
    pub joint_min: f64,
    /// Joint angle at which the piston is fully extended (rad; `joint_max_deg` in files).
    #[serde(rename = "joint_max_deg", with = "crate::units::degrees")]
    pub joint_max: f64,
}

/// Pressure drop below which orifice flow is taken as laminar (linear) to keep
/// the flow equation Lipschitz at zero drop (Pa).
pub const LAMINAR_PRESSURE: f64 = 1.0e5;

/// Signed orifice root `sign(Δp)·sqrt(|Δp|)`, linear below [`LAMINAR_PRESSURE`].
#[inline]
pub fn orifice_root(dp: f64) -> f64 {
    dp / dp.abs().max(LAMINAR_PRESSURE).sqrt()
}

impl CylinderParams {
    /// Valve flow gain `K_v = Q_n / sqrt(Δp_n)` (m³/(s·Pa^½)).
    pub fn flow_gain(&self) -> f64 {
        self.rated_flow / self.rated_pressure_drop.sqrt()
    }

    /// Full stroke (m).
    pub fn stroke(&self) -> f64 {
        self.mount.length(self.joint_max) - self.mount.length(self.joint_min)
    }

    /// Moment arm and chamber volumes at joint angle `theta` (rad), computing
    /// the cylinder length once.
    pub fn at(&self, theta: f64) -> CylinderState {
        let m = &self.mount;
        let length = m.length(theta);
        let l_min = m.length(self.joint_min);
        let stroke = m.length(self.joint_max) - l_min;
        let x = (length - l_min).clamp(0.0, stroke);
        CylinderState {
            moment_arm: m.a * m.b * (theta + m.offset).sin() / length,
            piston_volume: self.dead_volume + self.piston_area * x,
            annulus_volume: self.dead_volume + self.annulus_area * (stroke - x),
        }
    }

    /// Chamber flows `(Q_a, Q_b)` into the chambers (m³/s) for spool `xv` and pressures.
    pub fn valve_flows(&self, xv: f64, pa: f64, pb: f64) -> (f64, f64) {
        let kv = self.flow_gain();
        let (ps, pt) = (self.supply_pressure, self.tank_pressure);
        if xv >= 0.0 {
            (
                kv * xv * orifice_root(ps - pa),
                -kv * xv * orifice_root(pb - pt),
            )
        } else {
            (
                kv * xv * orifice_root(pa - pt),
                -kv * xv * orifice_root(ps - pb),
            )
        }
    }

    /// Hydraulic force on the piston `p_a A_a − p_b A_b` (N), before friction.
    pub fn pressure_force(&self, pa: f64, pb: f64) -> f64 {
        pa * self.piston_area - pb * self.annulus_area
    }

    /// Check that the parameters are physically meaningful.
    ///
    /// # Errors
    /// The name of the first offending field.
    pub fn validate(&self) -> Result<(), &'static str> {
        let positive = [
            (self.piston_area, "piston_area"),
            (self.annulus_area, "annulus_area"),
            (self.dead_volume, "dead_volume"),
            (self.supply_pressure, "supply_pressure"),
            (self.bulk_modulus, "bulk_modulus"),
            (self.rated_flow, "rated_flow"),
            (self.rated_pressure_drop, "rated_pressure_drop"),
            (self.valve_time_constant, "valve_time_constant"),
            (self.mount.a, "mount.a"),
            (self.mount.b, "mount.b"),
        ];
        for (v, name) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(name);
            }
        }
        if self.annulus_area >= self.piston_area {
            return Err("annulus_area");
        }
        if !(self.tank_pressure >= 0.0 && self.tank_pressure < self.supply_pressure) {
            return Err("tank_pressure");
        }
        if self.joint_max.is_nan() || self.joint_min.is_nan() || self.joint_max <= self.joint_min {
            return Err("joint_max");
        }
        let s = [self.joint_min, self.joint_max].map(|t| (t + self.mount.offset).sin());
        if s.iter().any(|&v| v <= 0.05) || self.joint_min + self.mount.offset <= 0.0 {
            return Err("mount.offset");
        }
        Ok(())
    }
}

/// Geometry-dependent quantities of a cylinder at one joint angle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CylinderState {
    /// `dl/dθ` (m/rad).
    pub moment_arm: f64,
    /// Cap-side chamber volume `V_a` (m³), never below the dead volume.
    pub piston_volume: f64,
    /// Rod-side chamber volume `V_b` (m³), never below the dead volume.
    pub annulus_volume: f64,
}

/// Force loop of the valve driver: spool command from desired and measured
/// piston force, feedback-linearised on nominal cylinder parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceLoop {
    /// Nominal cylinder parameters the loop inverts.
    pub nominal: CylinderParams,
    /// Closed-loop force bandwidth `ω_f` (rad/s).
    pub bandwidth: f64,
    /// Spool overlap the driver compensates, as a fraction of the stroke
    /// (0 = none): the "deadband jump" of a valve amplifier
    /// ([`overlap_compensated`]).
    pub overlap: f64,
}

/// Width of the ramp over which [`overlap_compensated`] adds its jump, as a
/// fraction of the spool stroke: a step at zero would flip the spool by
/// twice the overlap on every sign change of a demand that sits on the
/// pressure transducers' noise.
pub const OVERLAP_RAMP: f64 = 0.002;

/// Spool command `x` (fraction of stroke, in `[−1, 1]`) with an overlap
/// `overlap` added in its direction: `x + overlap · sat(x / OVERLAP_RAMP)`,
/// clamped to `[−1, 1]`.
///
/// A valve whose spool overlaps its ports by `d` passes no flow for
/// `|x| < d`. Behind the P force loop that is a band of force error
/// `d K_x / ω_f` in which the piston force does not follow the demand:
/// on the end effector (`K_x ≈ 3.4·10⁶ N/s`, `ω_f = 60 rad/s`) 2 % is
/// ±1.1 kN, ±90 N·m at the joint. The law's observer integrates through it
/// (its `ψ̂` ramps at a few hundred N·m/s), so a joint at rest stayed stuck
/// for 250-300 ms when the leader set off: 0.49° (`ee-free`) and 1.25°
/// (`all-free`) of the end effector's largest error, and 1.27° when it
/// left the wall in `ee-impact`. Compensating the overlap from the valve's
/// datasheet is what valve amplifiers do; an overlap compensated by less
/// than the true one leaves the rest of the band to the observer, by more
/// it makes the spool open on the null bias's side.
pub fn overlap_compensated(x: f64, overlap: f64) -> f64 {
    (x + overlap * crate::math::sat(x, OVERLAP_RAMP)).clamp(-1.0, 1.0)
}

impl ForceLoop {
    /// Spool command in `[−1, 1]` to make the piston force approach `force`
    /// (N), given chamber pressures (Pa), joint angle (rad) and joint velocity
    /// estimate (rad/s): `x_v = (ω_f (F_d − F) + k_h v_p) / K_x`, with the
    /// valve's overlap compensated ([`overlap_compensated`]).
    pub fn spool_command(&self, force: f64, pa: f64, pb: f64, theta: f64, theta_dot: f64) -> f64 {
        let c = &self.nominal;
        let st = c.at(theta);
        let v = st.moment_arm * theta_dot;
        let (va, vb) = (st.piston_volume, st.annulus_volume);
        let beta = c.bulk_modulus;
        let kh = beta * (c.piston_area * c.piston_area / va + c.annulus_area * c.annulus_area / vb);
        let demand = self.bandwidth * (force - c.pressure_force(pa, pb)) + kh * v;
        // Force-rate gain per unit spool in the direction the demand asks for.
        let (qa, qb) = c.valve_flows(demand.signum(), pa, pb);
        let kx = beta * (c.piston_area * qa / va - c.annulus_area * qb / vb) * demand.signum();
        if !(kx.is_finite() && kx > 0.0 && demand.is_finite()) {
            return 0.0;
        }
        overlap_compensated((demand / kx).clamp(-1.0, 1.0), self.overlap)
    }
}

#[cfg(test)]
mod overlap_tests {
    use super::*;

    /// A demand past the ramp gets the whole overlap in its direction, so an
    /// overlapped spool opens as a critically lapped one would; inside the
    /// ramp the jump grows continuously from zero; full stroke stays full.
    #[test]
    fn overlap_is_added_in_the_demand_direction() {
        let d = 0.02;
        assert_eq!(overlap_compensated(0.0, d), 0.0);
        assert!((overlap_compensated(0.01, d) - 0.03).abs() < 1e-12);
        assert!((overlap_compensated(-0.01, d) + 0.03).abs() < 1e-12);
        let half = overlap_compensated(0.5 * OVERLAP_RAMP, d);
        assert!((half - (0.5 * OVERLAP_RAMP + 0.5 * d)).abs() < 1e-12);
        assert_eq!(overlap_compensated(0.99, d), 1.0);
        assert_eq!(overlap_compensated(0.3, 0.0), 0.3);
    }
}
