//! Rigid-body model of the 3-DOF follower arm (eq 1 of 000) and the geometry of
//! its cylinder mounts.
//!
//! Joint 0 (base) turns about the vertical axis; joint 1 (link 2) and joint 2
//! (end effector) pitch in the vertical plane that the base turns. Pitch angles
//! are measured from the downward vertical, so gravity enters as `sin θ` as in
//! eqs 2-4. Links are slender rods with a point payload folded into the end
//! effector's mass and centre of mass.
//!
//! With `r2 = l_c2 sin θ1`, `r3 = L2 sin θ1 + l_c3 sin(θ1+θ2)` the horizontal
//! distances of the centres of mass from the base axis, the Lagrangian gives
//! (block-diagonal because no cross inertia couples yaw and pitch):
//!
//! * `M00 = I0 + m2 r2² + I2 sin²θ1 + m3 r3² + I3 sin²(θ1+θ2)`
//! * `M11 = m2 l_c2² + I2 + m3 (L2² + l_c3² + 2 L2 l_c3 cos θ2) + I3`
//! * `M12 = m3 (l_c3² + L2 l_c3 cos θ2) + I3`, `M22 = m3 l_c3² + I3`
//!
//! and the Christoffel symbols give the centrifugal/Coriolis vector
//! `c = [∂M00/∂θ1 θ̇0θ̇1 + ∂M00/∂θ2 θ̇0θ̇2,
//!       −½∂M00/∂θ1 θ̇0² − h(2θ̇1θ̇2 + θ̇2²),
//!       −½∂M00/∂θ2 θ̇0² + h θ̇1²]`, `h = m3 L2 l_c3 sin θ2`.

use nalgebra::{Matrix3, Vector3};

/// Standard gravity (m/s²).
pub const GRAVITY: f64 = 9.80665;

/// Mass properties of the arm (SI).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArmParams {
    /// Inertia of the base turntable about the vertical axis (kg·m²).
    pub base_inertia: f64,
    /// Link 2 length from joint 1 to joint 2 (m).
    pub link2_length: f64,
    /// Distance of link 2's centre of mass from joint 1 (m).
    pub link2_com: f64,
    /// Link 2 mass (kg).
    pub link2_mass: f64,
    /// Distance of the end effector's centre of mass from joint 2 (m).
    pub ee_com: f64,
    /// End-effector mass including tool (kg).
    pub ee_mass: f64,
    /// End-effector length, for its rod inertia (m).
    pub ee_length: f64,
}

impl Default for ArmParams {
    /// A 1.6 m reach dismantling arm: link 2 of 1.0 m and 45 kg, end effector
    /// (with cutting tool) of 0.6 m and 25 kg, base turntable 6 kg·m².
    fn default() -> Self {
        Self {
            base_inertia: 6.0,
            link2_length: 1.0,
            link2_com: 0.5,
            link2_mass: 45.0,
            ee_com: 0.35,
            ee_mass: 25.0,
            ee_length: 0.6,
        }
    }
}

impl ArmParams {
    /// Same arm with every mass and inertia scaled by `k` (for nominal-model mismatch).
    pub fn scaled_mass(&self, k: f64) -> Self {
        Self {
            base_inertia: self.base_inertia * k,
            link2_mass: self.link2_mass * k,
            ee_mass: self.ee_mass * k,
            ..*self
        }
    }

    fn rod_inertias(&self) -> (f64, f64) {
        (
            self.link2_mass * self.link2_length * self.link2_length / 12.0,
            self.ee_mass * self.ee_length * self.ee_length / 12.0,
        )
    }

    /// Joint-space inertia matrix `A(θ)` of eq 1 (kg·m²).
    pub fn mass_matrix(&self, q: &Vector3<f64>) -> Matrix3<f64> {
        let (i2, i3) = self.rod_inertias();
        let (m2, m3, l2, c2, c3) = (
            self.link2_mass,
            self.ee_mass,
            self.link2_length,
            self.link2_com,
            self.ee_com,
        );
        let (s1, s12) = (q[1].sin(), (q[1] + q[2]).sin());
        let cq2 = q[2].cos();
        let r2 = c2 * s1;
        let r3 = l2 * s1 + c3 * s12;
        let m00 = self.base_inertia + m2 * r2 * r2 + i2 * s1 * s1 + m3 * r3 * r3 + i3 * s12 * s12;
        let m11 = m2 * c2 * c2 + i2 + m3 * (l2 * l2 + c3 * c3 + 2.0 * l2 * c3 * cq2) + i3;
        let m12 = m3 * (c3 * c3 + l2 * c3 * cq2) + i3;
        let m22 = m3 * c3 * c3 + i3;
        Matrix3::new(m00, 0.0, 0.0, 0.0, m11, m12, 0.0, m12, m22)
    }

    /// Largest diagonal of [`mass_matrix`](Self::mass_matrix) per joint
    /// (kg·m²) over the pitch joints' travel `pitch_min ..= pitch_max` (rad,
    /// joints 1 and 2), sampled on a 41 × 41 grid (the base angle does not
    /// enter the mass matrix).
    pub fn max_diagonal_inertia(&self, pitch_min: [f64; 2], pitch_max: [f64; 2]) -> Vector3<f64> {
        let n = 40;
        let at =
            |k: usize, i: usize| pitch_min[k] + (pitch_max[k] - pitch_min[k]) * i as f64 / n as f64;
        let mut out = Vector3::zeros();
        for a in 0..=n {
            for b in 0..=n {
                let m = self.mass_matrix(&Vector3::new(0.0, at(0, a), at(1, b)));
                for j in 0..3 {
                    out[j] = f64::max(out[j], m[(j, j)]);
                }
            }
        }
        out
    }

    /// Centrifugal and Coriolis torques `B(θ, θ̇)` of eq 1 (N·m).
    pub fn coriolis(&self, q: &Vector3<f64>, qd: &Vector3<f64>) -> Vector3<f64> {
        let (i2, i3) = self.rod_inertias();
        let (m2, m3, l2, c2, c3) = (
            self.link2_mass,
            self.ee_mass,
            self.link2_length,
            self.link2_com,
            self.ee_com,
        );
        let (s1, c1) = (q[1].sin(), q[1].cos());
        let (s12, c12) = ((q[1] + q[2]).sin(), (q[1] + q[2]).cos());
        let r3 = l2 * s1 + c3 * s12;
        // ∂M00/∂θ1 and ∂M00/∂θ2
        let d1 = 2.0 * (m2 * c2 * c2 + i2) * s1 * c1
            + 2.0 * m3 * r3 * (l2 * c1 + c3 * c12)
            + 2.0 * i3 * s12 * c12;
        let d2 = 2.0 * m3 * r3 * c3 * c12 + 2.0 * i3 * s12 * c12;
        let h = m3 * l2 * c3 * q[2].sin();
        Vector3::new(
            d1 * qd[0] * qd[1] + d2 * qd[0] * qd[2],
            -0.5 * d1 * qd[0] * qd[0] - h * (2.0 * qd[1] * qd[2] + qd[2] * qd[2]),
            -0.5 * d2 * qd[0] * qd[0] + h * qd[1] * qd[1],
        )
    }

    /// Gravity torques `g(θ)` of eq 1 (N·m); the coupled form of eqs 2-4's
    /// `0.5 M g L sin θ` terms.
    pub fn gravity(&self, q: &Vector3<f64>) -> Vector3<f64> {
        let s1 = q[1].sin();
        let s12 = (q[1] + q[2]).sin();
        let g3 = self.ee_mass * GRAVITY * self.ee_com * s12;
        Vector3::new(
            0.0,
            self.link2_mass * GRAVITY * self.link2_com * s1
                + self.ee_mass * GRAVITY * self.link2_length * s1
                + g3,
            g3,
        )
    }

    /// Total kinetic energy `½ θ̇ᵀ A(θ) θ̇` (J), for checks.
    pub fn kinetic_energy(&self, q: &Vector3<f64>, qd: &Vector3<f64>) -> f64 {
        0.5 * qd.dot(&(self.mass_matrix(q) * qd))
    }

    /// Potential energy (J) with zero at the hanging configuration.
    pub fn potential_energy(&self, q: &Vector3<f64>) -> f64 {
        let z2 = -self.link2_com * q[1].cos();
        let z3 = -self.link2_length * q[1].cos() - self.ee_com * (q[1] + q[2]).cos();
        GRAVITY
            * (self.link2_mass * (z2 + self.link2_com)
                + self.ee_mass * (z3 + self.link2_length + self.ee_com))
    }
}

/// Where a cylinder is pinned: a triangle of sides `a` (joint to the pin on the
/// previous link), `b` (joint to the pin on the driven link) and the cylinder
/// length `l(θ) = sqrt(a² + b² − 2ab cos(θ + θ0))`. Extension increases `θ`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderMount {
    /// Pin distance on the previous link (m).
    pub a: f64,
    /// Pin distance on the driven link (m).
    pub b: f64,
    /// Mount angle offset `θ0` (rad; `offset_deg` in files); `θ + θ0` must stay in (0, π).
    #[serde(rename = "offset_deg", with = "crate::units::degrees")]
    pub offset: f64,
}

impl CylinderMount {
    /// Cylinder length (m) at joint angle `theta` (rad).
    pub fn length(&self, theta: f64) -> f64 {
        (self.a * self.a + self.b * self.b - 2.0 * self.a * self.b * (theta + self.offset).cos())
            .sqrt()
    }

    /// Moment arm `dl/dθ = a b sin(θ + θ0) / l` (m/rad): joint torque per
    /// cylinder force and piston velocity per joint velocity.
    pub fn moment_arm(&self, theta: f64) -> f64 {
        self.a * self.b * (theta + self.offset).sin() / self.length(theta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Energy balance checks M, c and g together: for a free (unforced, undamped)
    /// arm, `Ė = θ̇ᵀ(T − c − g) + θ̇ᵀ(½Ȧ θ̇)`; integrating M θ̈ = −c − g must keep
    /// kinetic + potential energy constant.
    #[test]
    fn free_arm_conserves_energy() {
        let p = ArmParams::default();
        let mut q = Vector3::new(0.0, 0.9, 0.6);
        let mut qd = Vector3::new(1.5, -0.8, 1.2);
        let e0 = p.kinetic_energy(&q, &qd) + p.potential_energy(&q);
        let dt = 1e-4;
        let f = |q: &Vector3<f64>, qd: &Vector3<f64>| {
            p.mass_matrix(q)
                .lu()
                .solve(&(-p.coriolis(q, qd) - p.gravity(q)))
                .unwrap()
        };
        for _ in 0..20_000 {
            let k1v = f(&q, &qd);
            let k1x = qd;
            let k2v = f(&(q + k1x * dt / 2.0), &(qd + k1v * dt / 2.0));
            let k2x = qd + k1v * dt / 2.0;
            let k3v = f(&(q + k2x * dt / 2.0), &(qd + k2v * dt / 2.0));
            let k3x = qd + k2v * dt / 2.0;
            let k4v = f(&(q + k3x * dt), &(qd + k3v * dt));
            let k4x = qd + k3v * dt;
            q += (k1x + 2.0 * k2x + 2.0 * k3x + k4x) * dt / 6.0;
            qd += (k1v + 2.0 * k2v + 2.0 * k3v + k4v) * dt / 6.0;
        }
        let e1 = p.kinetic_energy(&q, &qd) + p.potential_energy(&q);
        assert!((e1 - e0).abs() < 1e-6 * e0.abs().max(1.0), "{e0} -> {e1}");
    }

    #[test]
    fn gravity_is_the_gradient_of_potential_energy() {
        let p = ArmParams::default();
        let q = Vector3::new(0.3, 0.7, -0.4);
        let g = p.gravity(&q);
        for i in 0..3 {
            let mut dq = Vector3::zeros();
            dq[i] = 1e-6;
            let num = (p.potential_energy(&(q + dq)) - p.potential_energy(&(q - dq))) / 2e-6;
            assert!((num - g[i]).abs() < 1e-5, "joint {i}: {num} vs {}", g[i]);
        }
    }

    #[test]
    fn moment_arm_is_the_derivative_of_length() {
        let m = CylinderMount {
            a: 0.4,
            b: 0.1,
            offset: 0.8,
        };
        for &th in &[-0.1, 0.5, 1.5] {
            let num = (m.length(th + 1e-7) - m.length(th - 1e-7)) / 2e-7;
            assert!((num - m.moment_arm(th)).abs() < 1e-7);
        }
    }
}
