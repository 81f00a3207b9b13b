//! Environment: a plane wall the tool meets in task space (rigid, or a lid
//! that gives way past a force, [`Give`]), and a payload the tool picks up
//! and puts down.
//!
//! Frame: origin at the base axis on joint 1, `z` up, `x` along the arm's
//! vertical plane at base angle 0, `y = z × x`. The tool point is at
//! `p = (r cos θ0, r sin θ0, z)` with `r = L2 sin θ1 + L_t sin(θ1+θ2)` and
//! `z = −L2 cos θ1 − L_t cos(θ1+θ2)` (pitch angles from the downward
//! vertical, as in [`teleop_control::arm`]).

use nalgebra::{Matrix3, Vector3};
use teleop_control::arm::ArmParams;

/// Where the tool point is on the arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolKinematics {
    /// Joint 1 to joint 2 (m).
    pub link2_length: f64,
    /// Joint 2 to the tool point (m).
    pub tool_length: f64,
}

impl ToolKinematics {
    /// Tool point (m) at joint angles `q` (rad).
    pub fn position(&self, q: &Vector3<f64>) -> Vector3<f64> {
        let (l2, lt) = (self.link2_length, self.tool_length);
        let r = l2 * q[1].sin() + lt * (q[1] + q[2]).sin();
        let z = -l2 * q[1].cos() - lt * (q[1] + q[2]).cos();
        Vector3::new(r * q[0].cos(), r * q[0].sin(), z)
    }

    /// Jacobian `∂p/∂θ` (m/rad): column `j` is the tool velocity per unit θ̇_j.
    pub fn jacobian(&self, q: &Vector3<f64>) -> Matrix3<f64> {
        let (l2, lt) = (self.link2_length, self.tool_length);
        let (s1, c1) = q[1].sin_cos();
        let (s12, c12) = (q[1] + q[2]).sin_cos();
        let (s0, c0) = q[0].sin_cos();
        let r = l2 * s1 + lt * s12;
        let (dr1, dr2) = (l2 * c1 + lt * c12, lt * c12);
        let (dz1, dz2) = (l2 * s1 + lt * s12, lt * s12);
        Matrix3::new(
            -r * s0,
            dr1 * c0,
            dr2 * c0,
            r * c0,
            dr1 * s0,
            dr2 * s0,
            0.0,
            dz1,
            dz2,
        )
    }
}

/// A plane wall: spring-damper along its normal (it only pushes), Coulomb
/// friction along its surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall {
    /// A point of the plane (m).
    pub point: Vector3<f64>,
    /// Unit normal pointing out of the wall into free space.
    pub normal: Vector3<f64>,
    /// Contact stiffness (N/m).
    pub stiffness: f64,
    /// Contact damping (N·s/m).
    pub damping: f64,
    /// Coulomb friction coefficient along the surface.
    pub friction: f64,
    /// Whether the surface gives way past a force (a box lid).
    pub give: Option<Give>,
}

/// A surface that gives way, as the cardboard box lid of 001 §5.1: its
/// spring is the wall's `stiffness` up to `force`, then it yields and the
/// push grows only at `stiffness` per metre of further travel. Elastic (the
/// lid springs back when the tool leaves): a buckling lid with a soft
/// spring under it, not a plastic one, so the contact needs no state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Give {
    /// Spring force at which the surface yields (N).
    pub force: f64,
    /// Spring rate once yielded (N/m).
    pub stiffness: f64,
}

impl Give {
    /// 001 §5.1's box lid: it holds about 7 N, then sags at 50 N/m (a lid
    /// pushed 10 cm in past the buckle pushes back 12 N).
    pub const BOX_LID: Give = Give {
        force: 7.0,
        stiffness: 50.0,
    };
}

/// Sliding speed below which the wall's Coulomb friction is taken as linear
/// in speed (m/s). With the stiff wall's ~1.5 kN and μ = 0.3 this is a
/// tangential damping of 4.5e4 N·s/m, well inside what RK4 at 0.5 ms
/// integrates stably through the arm's levers.
pub const WALL_SLIP_VELOCITY: f64 = 0.01;

/// Stiffness and damping of the named wall presets `(N/m, N·s/m)`.
pub fn preset(name: &str) -> Option<(f64, f64)> {
    match name {
        // a concrete or steel structure seen through the tool's compliance
        "stiff" => Some((2.0e5, 1500.0)),
        // insulation, a sand-bag, a rubber-lined fixture
        "compliant" => Some((2.0e4, 400.0)),
        _ => None,
    }
}

impl Wall {
    /// The wall through the tool point at pose `q` (rad) that the tool meets
    /// when the end effector moves on towards larger angles: its normal is
    /// against the tool's velocity for `+θ2` there, tilted by `tilt` (rad)
    /// out of the arm's vertical plane (towards `−y`), so that the base
    /// carries a share of the load too.
    pub fn facing_tool(
        kin: &ToolKinematics,
        q: &Vector3<f64>,
        tilt: f64,
        stiffness: f64,
        damping: f64,
        friction: f64,
    ) -> Self {
        let j = kin.jacobian(q);
        let along: Vector3<f64> = j.column(2).normalize();
        // the horizontal direction normal to the arm's plane at this base angle
        let side = Vector3::new(-q[0].sin(), q[0].cos(), 0.0);
        let normal = (-along * tilt.cos() - side * tilt.sin()).normalize();
        Self {
            point: kin.position(q),
            normal,
            stiffness,
            damping,
            friction,
            give: None,
        }
    }

    /// This wall, giving way as `give` says.
    pub fn with_give(self, give: Option<Give>) -> Self {
        Self { give, ..self }
    }

    /// The normal spring force (N) at penetration `pen` (m, > 0): `k·pen`,
    /// past a [`Give`]'s force `F_y + k_y (pen − F_y/k)`.
    fn spring(&self, pen: f64) -> f64 {
        let elastic = self.stiffness * pen;
        match self.give {
            Some(g) if elastic > g.force => {
                g.force + g.stiffness * (pen - g.force / self.stiffness)
            }
            _ => elastic,
        }
    }

    /// Force of the wall on the tool (N) at tool position `p` (m) and velocity `v` (m/s).
    pub fn force(&self, p: &Vector3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        let pen = -self.normal.dot(&(p - self.point));
        if pen <= 0.0 {
            return Vector3::zeros();
        }
        let vn = self.normal.dot(v);
        let push = (self.spring(pen) - self.damping * vn).max(0.0);
        let vt = v - self.normal * vn;
        let speed = vt.norm();
        let fric = -vt * (self.friction * push / speed.max(WALL_SLIP_VELOCITY));
        self.normal * push + fric
    }

    /// Reaction torque `τ_e = −Jᵀ F` on each joint (N·m), in the sign of
    /// eq 37 (positive opposes motion in +θ), for joint angles `q` (rad) and
    /// rates `qd` (rad/s).
    pub fn torque(
        &self,
        kin: &ToolKinematics,
        q: &Vector3<f64>,
        qd: &Vector3<f64>,
    ) -> Vector3<f64> {
        self.torque_at(&kin.position(q), &kin.jacobian(q), qd)
    }

    /// [`torque`](Self::torque) for a tool point `p` (m) and Jacobian `j`
    /// (m/rad) already computed.
    #[inline]
    pub fn torque_at(&self, p: &Vector3<f64>, j: &Matrix3<f64>, qd: &Vector3<f64>) -> Vector3<f64> {
        if self.normal.dot(&(p - self.point)) >= 0.0 {
            return Vector3::zeros();
        }
        -(j.transpose() * self.force(p, &(j * qd)))
    }
}

/// A mass the tool picks up at one time and puts down at another.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Payload {
    /// Mass (kg), held as a point at the tool point.
    pub mass: f64,
    /// When it is picked up (s of simulated time).
    pub pick_up: f64,
    /// When it is put down (s).
    pub put_down: f64,
}

impl Payload {
    /// Whether the tool holds the payload at time `t` (s).
    pub fn held(&self, t: f64) -> bool {
        t >= self.pick_up && t < self.put_down
    }
}

/// The arm's mass properties with a point mass `mass` (kg) at distance
/// `at` (m) from joint 2 along the end effector: the end effector's mass,
/// centre of mass and (through an equivalent rod length) its inertia about
/// the new centre of mass, `I = I_3 + m_3 (c_3 − c)² + m_p (a − c)²`.
pub fn with_point_mass(arm: &ArmParams, mass: f64, at: f64) -> ArmParams {
    if mass <= 0.0 {
        return *arm;
    }
    let (m3, c3) = (arm.ee_mass, arm.ee_com);
    let m = m3 + mass;
    let c = (m3 * c3 + mass * at) / m;
    let i3 = m3 * arm.ee_length * arm.ee_length / 12.0;
    let i = i3 + m3 * (c3 - c).powi(2) + mass * (at - c).powi(2);
    ArmParams {
        ee_mass: m,
        ee_com: c,
        ee_length: (12.0 * i / m).sqrt(),
        ..*arm
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const KIN: ToolKinematics = ToolKinematics {
        link2_length: 1.0,
        tool_length: 0.6,
    };

    #[test]
    fn jacobian_is_the_derivative_of_the_tool_point() {
        let q = Vector3::new(0.4, 0.6, 0.8);
        let j = KIN.jacobian(&q);
        for k in 0..3 {
            let mut dq = Vector3::zeros();
            dq[k] = 1e-7;
            let num = (KIN.position(&(q + dq)) - KIN.position(&(q - dq))) / 2e-7;
            assert!((num - j.column(k)).norm() < 1e-7, "column {k}");
        }
    }

    /// The hand case: a wall pushing on the tool with force F along its
    /// normal loads each joint with F times that joint's lever arm, the
    /// distance from the joint axis to the line of action of the force.
    #[test]
    fn contact_torque_is_wall_force_times_lever_arm() {
        let start = Vector3::new(0.0, 30f64.to_radians(), 45f64.to_radians());
        let wall = Wall::facing_tool(&KIN, &start, 0.0, 1.0e5, 0.0, 0.0);
        // 1 mm further on in θ2 only: penetration ≈ L_t · 1 mm / L_t
        let q = start + Vector3::new(0.0, 0.0, 1e-3 / KIN.tool_length);
        let p = KIN.position(&q);
        let f = wall.force(&p, &Vector3::zeros());
        let tau = wall.torque(&KIN, &q, &Vector3::zeros());
        let fmag = f.norm();
        assert!((fmag - 100.0).abs() < 0.1, "{fmag}");
        // lever arm about an axis through `o` along `axis` of a force through p
        let lever = |o: Vector3<f64>, axis: Vector3<f64>| (p - o).cross(&f).dot(&axis) / fmag;
        // joints 1 and 2 turn about −y (pitch from the downward vertical towards +x)
        let j2 = Vector3::new(
            KIN.link2_length * start[1].sin(),
            0.0,
            -KIN.link2_length * start[1].cos(),
        );
        let pitch = -Vector3::y();
        let expect = [
            lever(Vector3::zeros(), Vector3::z()),
            lever(Vector3::zeros(), pitch),
            lever(j2, pitch),
        ];
        for k in 0..3 {
            // τ_e opposes +θ: minus the wall's moment about the joint axis
            assert!(
                (tau[k] + fmag * expect[k]).abs() < 1e-6 * fmag,
                "joint {k}: {} vs {}",
                tau[k],
                -fmag * expect[k]
            );
        }
        // the end effector's lever is the tool length (normal ⟂ tool), link 2's is longer
        assert!((tau[2] - fmag * KIN.tool_length).abs() < 1e-3 * fmag);
        assert!(tau[1] > tau[2]);
        assert_eq!(tau[0], 0.0);
        // out of contact: nothing
        assert_eq!(
            wall.torque(&KIN, &(start - q + start), &Vector3::zeros()),
            Vector3::zeros()
        );
    }

    #[test]
    fn wall_only_pushes_and_friction_opposes_sliding() {
        let w = Wall {
            point: Vector3::zeros(),
            normal: Vector3::z(),
            stiffness: 1000.0,
            damping: 100.0,
            friction: 0.5,
            give: None,
        };
        let p = Vector3::new(0.0, 0.0, -0.01);
        // leaving fast: damping cannot make it pull
        assert_eq!(w.force(&p, &Vector3::new(0.0, 0.0, 5.0)), Vector3::zeros());
        let f = w.force(&p, &Vector3::new(1.0, 0.0, 0.0));
        assert!((f.z - 10.0).abs() < 1e-12 && (f.x + 5.0).abs() < 1e-12);
    }

    #[test]
    fn a_lid_gives_way_past_its_force() {
        let w = Wall {
            point: Vector3::zeros(),
            normal: Vector3::z(),
            stiffness: 2.0e4,
            damping: 0.0,
            friction: 0.0,
            give: Some(Give::BOX_LID),
        };
        let push = |pen: f64| w.force(&Vector3::new(0.0, 0.0, -pen), &Vector3::zeros()).z;
        // below the buckle: the wall's spring
        assert!((push(2.0e-4) - 4.0).abs() < 1e-9);
        // at and past it: 7 N, then 50 N/m
        assert!((push(3.5e-4) - 7.0).abs() < 1e-9);
        assert!((push(0.1 + 3.5e-4) - 12.0).abs() < 1e-9);
        let rigid = w.with_give(None);
        assert!(
            (rigid
                .force(&Vector3::new(0.0, 0.0, -0.01), &Vector3::zeros())
                .z
                - 200.0)
                .abs()
                < 1e-9
        );
    }

    #[test]
    fn point_mass_adds_its_gravity_and_inertia() {
        let arm = ArmParams::default();
        let loaded = with_point_mass(&arm, 10.0, 0.6);
        let q = Vector3::new(0.0, 0.5, 0.7);
        let g = 10.0 * teleop_control::arm::GRAVITY * 0.6 * 1.2f64.sin();
        assert!((loaded.gravity(&q)[2] - arm.gravity(&q)[2] - g).abs() < 1e-9);
        let m22 = arm.mass_matrix(&q)[(2, 2)] + 10.0 * 0.36;
        assert!((loaded.mass_matrix(&q)[(2, 2)] - m22).abs() < 1e-9);
    }
}
