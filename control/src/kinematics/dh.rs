//! Serial chains in standard Denavit-Hartenberg form (001 §2.2, after Spong
//! et al.): `A_i = Rot_z(θ_i) Trans_z(d_i) Trans_x(a_i) Rot_x(α_i)`, forward
//! kinematics `⁰ₙT = A_1 ⋯ A_n` (eq 2.1) and the geometric Jacobian of the
//! last frame's origin (eqs 2.3-2.5): for revolute joint `i`,
//! `J_v,i = k_{i−1} × (O_n − O_{i−1})`, `J_ω,i = k_{i−1}`.
//!
//! Lengths are in whatever unit the parameters are given in (SI inside this
//! project); the linear rows of the Jacobian carry that unit per radian and
//! the angular rows none, so the Jacobian is right in any unit system as long
//! as forces and lengths share it (001 §5.6 went wrong mixing them).

use nalgebra::{Isometry3, Matrix3, SMatrix, Translation3, UnitQuaternion, Vector3};

/// One link of a DH table (revolute joint).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhLink {
    /// Offset `d` along the previous `z` (m).
    pub d: f64,
    /// Length `a` along the new `x` (m).
    pub a: f64,
    /// Twist `α` about the new `x` (rad).
    pub alpha: f64,
    /// Constant added to the joint variable: `θ_i = q_i + offset` (rad), as
    /// Table 2.1 of 001's `θ2 − π/2`.
    pub offset: f64,
}

impl DhLink {
    /// `A_i` for joint variable `q` (rad).
    pub fn transform(&self, q: f64) -> Isometry3<f64> {
        let theta = q + self.offset;
        Isometry3::from_parts(
            Translation3::new(0.0, 0.0, self.d),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
        ) * Isometry3::from_parts(
            Translation3::new(self.a, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.alpha),
        )
    }
}

/// An `N`-joint revolute chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhChain<const N: usize> {
    /// The links, base to tool.
    pub links: [DhLink; N],
}

impl<const N: usize> DhChain<N> {
    /// The same chain with every length multiplied by `factor` (for the
    /// unit-independence tests, and for tables given in other units).
    pub fn scaled(&self, factor: f64) -> Self {
        let mut c = *self;
        for l in &mut c.links {
            l.d *= factor;
            l.a *= factor;
        }
        c
    }

    /// Every frame `⁰ᵢT`, `i = 1 ..= N` (index `i − 1`).
    pub fn frames(&self, q: &SMatrix<f64, N, 1>) -> [Isometry3<f64>; N] {
        let mut out = [Isometry3::identity(); N];
        let mut t = Isometry3::identity();
        for (i, l) in self.links.iter().enumerate() {
            t *= l.transform(q[i]);
            out[i] = t;
        }
        out
    }

    /// `⁰ₙT` (eq 2.1).
    pub fn forward(&self, q: &SMatrix<f64, N, 1>) -> Isometry3<f64> {
        self.frames(q)[N - 1]
    }

    /// The geometric Jacobian of the last frame's origin in the base frame,
    /// rows `[v; ω]` (eqs 2.3-2.5).
    pub fn jacobian(&self, q: &SMatrix<f64, N, 1>) -> SMatrix<f64, 6, N> {
        let frames = self.frames(q);
        let on = frames[N - 1].translation.vector;
        let mut j = SMatrix::<f64, 6, N>::zeros();
        for i in 0..N {
            let (k, o) = if i == 0 {
                (Vector3::z(), Vector3::zeros())
            } else {
                let f = frames[i - 1];
                (f.rotation * Vector3::z(), f.translation.vector)
            };
            let v = k.cross(&(on - o));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&k);
        }
        j
    }
}

/// The rotation matrix of a pose.
pub fn rotation(pose: &Isometry3<f64>) -> Matrix3<f64> {
    *pose.rotation.to_rotation_matrix().matrix()
}
