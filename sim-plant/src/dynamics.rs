//! The arm's equations evaluated with the joint angles' sines and cosines
//! computed once per derivative: rigid-body terms of eq 1 (the same as
//! [`ArmParams::mass_matrix`], [`ArmParams::coriolis`] and
//! [`ArmParams::gravity`], which the tests below hold them to), tool
//! kinematics, and cylinder geometry with its constant parts precomputed.
//! The plant's derivative runs eight times per control tick; this is where
//! `teleop sim` spends its time.

use nalgebra::{Matrix3, Vector3};
use teleop_control::arm::{ArmParams, GRAVITY};
use teleop_control::hydraulic::CylinderParams;

/// Sines and cosines of `θ0, θ1, θ2, θ1 + θ2`.
#[derive(Debug, Clone, Copy)]
pub struct Trig {
    /// `sin θ0, cos θ0`.
    pub s0: f64,
    /// `cos θ0`.
    pub c0: f64,
    /// `sin θ1`.
    pub s1: f64,
    /// `cos θ1`.
    pub c1: f64,
    /// `sin θ2`.
    pub s2: f64,
    /// `cos θ2`.
    pub c2: f64,
    /// `sin(θ1 + θ2)`.
    pub s12: f64,
    /// `cos(θ1 + θ2)`.
    pub c12: f64,
}

impl Trig {
    /// From joint angles (rad).
    #[inline]
    pub fn new(q: &Vector3<f64>) -> Self {
        let (s0, c0) = q[0].sin_cos();
        let (s1, c1) = q[1].sin_cos();
        let (s2, c2) = q[2].sin_cos();
        Self {
            s0,
            c0,
            s1,
            c1,
            s2,
            c2,
            s12: s1 * c2 + c1 * s2,
            c12: c1 * c2 - s1 * s2,
        }
    }
}

/// Inertia matrix, centrifugal/Coriolis and gravity torques of eq 1 (see
/// [`teleop_control::arm`] for the formulas), from precomputed trig.
#[inline]
pub fn rigid_body(
    a: &ArmParams,
    t: &Trig,
    qd: &Vector3<f64>,
) -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>) {
    let i2 = a.link2_mass * a.link2_length * a.link2_length / 12.0;
    let i3 = a.ee_mass * a.ee_length * a.ee_length / 12.0;
    let (m2, m3, l2, c2, c3) = (
        a.link2_mass,
        a.ee_mass,
        a.link2_length,
        a.link2_com,
        a.ee_com,
    );
    let r2 = c2 * t.s1;
    let r3 = l2 * t.s1 + c3 * t.s12;
    let m00 = a.base_inertia + m2 * r2 * r2 + i2 * t.s1 * t.s1 + m3 * r3 * r3 + i3 * t.s12 * t.s12;
    let m11 = m2 * c2 * c2 + i2 + m3 * (l2 * l2 + c3 * c3 + 2.0 * l2 * c3 * t.c2) + i3;
    let m12 = m3 * (c3 * c3 + l2 * c3 * t.c2) + i3;
    let m22 = m3 * c3 * c3 + i3;
    let m = Matrix3::new(m00, 0.0, 0.0, 0.0, m11, m12, 0.0, m12, m22);
    let d1 = 2.0 * (m2 * c2 * c2 + i2) * t.s1 * t.c1
        + 2.0 * m3 * r3 * (l2 * t.c1 + c3 * t.c12)
        + 2.0 * i3 * t.s12 * t.c12;
    let d2 = 2.0 * m3 * r3 * c3 * t.c12 + 2.0 * i3 * t.s12 * t.c12;
    let h = m3 * l2 * c3 * t.s2;
    let cor = Vector3::new(
        d1 * qd[0] * qd[1] + d2 * qd[0] * qd[2],
        -0.5 * d1 * qd[0] * qd[0] - h * (2.0 * qd[1] * qd[2] + qd[2] * qd[2]),
        -0.5 * d2 * qd[0] * qd[0] + h * qd[1] * qd[1],
    );
    let g3 = m3 * GRAVITY * c3 * t.s12;
    let grav = Vector3::new(
        0.0,
        m2 * GRAVITY * c2 * t.s1 + m3 * GRAVITY * l2 * t.s1 + g3,
        g3,
    );
    (m, cor, grav)
}

/// Tool point (m) and its Jacobian (m/rad) for link length `l2` and tool
/// length `lt` (m); the formulas of [`crate::environment::ToolKinematics`].
#[inline]
pub fn tool(l2: f64, lt: f64, t: &Trig) -> (Vector3<f64>, Matrix3<f64>) {
    let r = l2 * t.s1 + lt * t.s12;
    let z = -l2 * t.c1 - lt * t.c12;
    let (dr1, dr2) = (l2 * t.c1 + lt * t.c12, lt * t.c12);
    let (dz1, dz2) = (l2 * t.s1 + lt * t.s12, lt * t.s12);
    let p = Vector3::new(r * t.c0, r * t.s0, z);
    let j = Matrix3::new(
        -r * t.s0,
        dr1 * t.c0,
        dr2 * t.c0,
        r * t.c0,
        dr1 * t.s0,
        dr2 * t.s0,
        0.0,
        dz1,
        dz2,
    );
    (p, j)
}

/// A cylinder's mount geometry with its constant parts precomputed.
#[derive(Debug, Clone, Copy)]
pub struct Geometry {
    ab: f64,
    a2b2: f64,
    cos_off: f64,
    sin_off: f64,
    l_min: f64,
    stroke: f64,
    dead: f64,
    piston: f64,
    annulus: f64,
}

impl Geometry {
    /// For a cylinder.
    pub fn new(c: &CylinderParams) -> Self {
        let m = &c.mount;
        let l_min = m.length(c.joint_min);
        Self {
            ab: m.a * m.b,
            a2b2: m.a * m.a + m.b * m.b,
            cos_off: m.offset.cos(),
            sin_off: m.offset.sin(),
            l_min,
            stroke: m.length(c.joint_max) - l_min,
            dead: c.dead_volume,
            piston: c.piston_area,
            annulus: c.annulus_area,
        }
    }

    /// Moment arm (m/rad) and chamber volumes `(V_a, V_b)` (m³) for the
    /// joint angle's sine and cosine; as [`CylinderParams::at`].
    #[inline]
    pub fn at(&self, s: f64, c: f64) -> (f64, f64, f64) {
        let cos = c * self.cos_off - s * self.sin_off;
        let sin = s * self.cos_off + c * self.sin_off;
        let length = (self.a2b2 - 2.0 * self.ab * cos).sqrt();
        let x = (length - self.l_min).clamp(0.0, self.stroke);
        (
            self.ab * sin / length,
            self.dead + self.piston * x,
            self.dead + self.annulus * (self.stroke - x),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::environment::ToolKinematics;

    #[test]
    fn fused_terms_equal_the_models_own() {
        let arm = ArmParams {
            ee_com: 0.31,
            ..ArmParams::default()
        };
        let cyl = crate::HydraulicArmParams::datasheet().cylinders[1];
        let kin = ToolKinematics {
            link2_length: 1.0,
            tool_length: 0.6,
        };
        for q in [Vector3::new(0.3, 0.7, -0.2), Vector3::new(-1.2, 1.4, 0.9)] {
            let qd = Vector3::new(0.5, -0.3, 1.1);
            let t = Trig::new(&q);
            let (m, c, g) = rigid_body(&arm, &t, &qd);
            assert!((m - arm.mass_matrix(&q)).norm() < 1e-9);
            assert!((c - arm.coriolis(&q, &qd)).norm() < 1e-9);
            assert!((g - arm.gravity(&q)).norm() < 1e-9);
            let (p, j) = tool(1.0, 0.6, &t);
            assert!((p - kin.position(&q)).norm() < 1e-12);
            assert!((j - kin.jacobian(&q)).norm() < 1e-12);
            let st = cyl.at(q[2]);
            let (r, va, vb) = Geometry::new(&cyl).at(t.s2, t.c2);
            assert!((r - st.moment_arm).abs() < 1e-12);
            assert!(
                (va - st.piston_volume).abs() < 1e-15 && (vb - st.annulus_volume).abs() < 1e-15
            );
        }
    }
}
