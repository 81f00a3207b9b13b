//! Seal and bearing friction with stiction: a Stribeck curve while sliding
//! and a stick/slip state machine (Karnopp) at rest.
//!
//! While a joint slips in direction `s = ±1`, its friction is
//! `−s (F_c + (F_s − F_c) exp(−(v/v_s)²))` (the Stribeck curve; viscous
//! friction is added separately). The direction is a mode, fixed within an
//! integration step, so the integrator never sees `sign(v)` jump. When the
//! velocity reaches zero the joint sticks: it is held exactly (θ̈ = 0), and
//! the torque friction must supply to hold it is computed from the other
//! forces. It breaks away when that torque exceeds `F_s`. This holds a
//! stopped joint against any torque below break-away without the chatter of
//! a `tanh` or of an explicit LuGre bristle state at 1 kHz, and it needs no
//! stiff state.

/// Static friction and Stribeck velocity of one seal or bearing.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Stiction {
    /// Break-away friction `F_s` (N for a cylinder seal, N·m for the base
    /// bearing); must be at least the Coulomb level.
    pub static_friction: f64,
    /// Stribeck velocity `v_s` (m/s for a seal, rad/s for the base), > 0.
    pub stribeck_velocity: f64,
}

/// Whether a joint is held by static friction or slides.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrictionMode {
    /// Held: velocity zero until the holding torque exceeds break-away.
    Stuck,
    /// Sliding towards +θ (`1`) or −θ (`-1`).
    Slip(i8),
}

impl Stiction {
    /// Sliding friction magnitude at speed `v` (Stribeck curve) for Coulomb level `fc`.
    #[inline]
    pub fn sliding(&self, fc: f64, v: f64) -> f64 {
        let r = v / self.stribeck_velocity;
        let r2 = r * r;
        // exp(−40) is below 1e-17: skip it at speed
        let peak = if r2 < 40.0 { (-r2).exp() } else { 0.0 };
        fc + (self.static_friction - fc).max(0.0) * peak
    }
}

/// Joint accelerations of the arm with some joints stuck, and the friction
/// torque each stuck joint needs: solves `M θ̈ = rhs + τ_f` with `θ̈_j = 0`
/// and `τ_f,j` unknown on stuck joints, `τ_f,j = 0` on the others. `M` is the
/// block-diagonal inertia of [`ArmParams::mass_matrix`](teleop_control::arm::ArmParams::mass_matrix)
/// (base alone, then the 2×2 pitch block).
pub fn constrained_acceleration(
    m: &nalgebra::Matrix3<f64>,
    rhs: &nalgebra::Vector3<f64>,
    stuck: [bool; 3],
) -> (nalgebra::Vector3<f64>, nalgebra::Vector3<f64>) {
    let mut qdd = nalgebra::Vector3::zeros();
    let mut hold = nalgebra::Vector3::zeros();
    if stuck[0] {
        hold[0] = -rhs[0];
    } else {
        qdd[0] = rhs[0] / m[(0, 0)];
    }
    match (stuck[1], stuck[2]) {
        (false, false) => {
            let det = m[(1, 1)] * m[(2, 2)] - m[(1, 2)] * m[(2, 1)];
            qdd[1] = (m[(2, 2)] * rhs[1] - m[(1, 2)] * rhs[2]) / det;
            qdd[2] = (m[(1, 1)] * rhs[2] - m[(2, 1)] * rhs[1]) / det;
        }
        (true, false) => {
            qdd[2] = rhs[2] / m[(2, 2)];
            hold[1] = m[(1, 2)] * qdd[2] - rhs[1];
        }
        (false, true) => {
            qdd[1] = rhs[1] / m[(1, 1)];
            hold[2] = m[(2, 1)] * qdd[1] - rhs[2];
        }
        (true, true) => {
            hold[1] = -rhs[1];
            hold[2] = -rhs[2];
        }
    }
    (qdd, hold)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn stribeck_curve_falls_from_static_to_coulomb() {
        let s = Stiction {
            static_friction: 450.0,
            stribeck_velocity: 0.005,
        };
        assert!((s.sliding(300.0, 0.0) - 450.0).abs() < 1e-9);
        assert!((s.sliding(300.0, 0.05) - 300.0).abs() < 1e-6);
    }

    #[test]
    fn a_stuck_joint_needs_what_the_other_forces_leave() {
        let m = Matrix3::new(5.0, 0.0, 0.0, 0.0, 4.0, 1.0, 0.0, 1.0, 2.0);
        let rhs = Vector3::new(3.0, 2.0, 4.0);
        let (qdd, hold) = constrained_acceleration(&m, &rhs, [true, true, false]);
        assert_eq!((qdd[0], qdd[1]), (0.0, 0.0));
        assert!((qdd[2] - 2.0).abs() < 1e-12);
        // row 1: 4·0 + 1·2 = 2 + τ_f  →  τ_f = 0
        assert!((hold[1] - 0.0).abs() < 1e-12 && (hold[0] + 3.0).abs() < 1e-12);
        let (qdd, _) = constrained_acceleration(&m, &rhs, [false; 3]);
        assert!((m * qdd - rhs).norm() < 1e-12);
    }
}
