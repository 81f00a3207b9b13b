//! Rigid-body dynamics of a DH chain by the recursive Newton-Euler algorithm
//! (Luh, Walker & Paul 1980), every quantity in base coordinates:
//!
//! * outward, per link `i` with axis `z_{i−1}` through `O_{i−1}`:
//!   `ω_i = ω_{i−1} + q̇_i z`, `α_i = α_{i−1} + q̈_i z + q̇_i ω_{i−1} × z`,
//!   `a_i = a_{i−1} + α_i × Δ + ω_i × (ω_i × Δ)` for the origin
//!   (`Δ = O_i − O_{i−1}`) and the same to the centre of mass `p_ci`;
//!   gravity enters as the base's acceleration `a_0 = −g`;
//! * inward: `f_i = f_{i+1} + m_i a_ci`,
//!   `n_i = n_{i+1} + Δ × f_{i+1} + (p_ci − O_{i−1}) × m_i a_ci + I_i α_i + ω_i × I_i ω_i`,
//!   `τ_i = n_i · z_{i−1}`.
//!
//! From it: `M(q)` column by column (unit accelerations, no velocity, no
//! gravity), the velocity terms `h(q, q̇)`, the gravity torque `G(q)`, and the
//! forward dynamics `q̈ = M⁻¹(τ − h − G)`. The controllers' nominal model
//! and the simulator's true plant are the same code with different
//! parameters (issue 10's 6-DOF system); the tests check it against the
//! closed-form Lagrangian of the 3-DOF arm of 000 ([`crate::arm`]).

use super::dh::DhChain;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// Mass properties of one link, in its own DH frame (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkInertia {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the link's frame (m).
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass, in the link's frame (kg·m²).
    pub inertia: Matrix3<f64>,
}

/// A chain with the mass properties of its links.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidChain<const N: usize> {
    /// Geometry.
    pub chain: DhChain<N>,
    /// Mass properties, link by link.
    pub links: [LinkInertia; N],
    /// Gravity in base coordinates (m/s²), e.g. `(0, 0, −9.80665)`.
    pub gravity: Vector3<f64>,
}

impl<const N: usize> RigidChain<N> {
    /// Joint torques for the motion `(q, q̇, q̈)`, with gravity scaled by
    /// `gravity_scale` (0 or 1).
    pub fn inverse_dynamics(
        &self,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        qdd: &SVector<f64, N>,
        gravity_scale: f64,
    ) -> SVector<f64, N> {
        let frames = self.chain.frames(q);
        let mut w = [Vector3::zeros(); N];
        let mut alpha = [Vector3::zeros(); N];
        let mut a_com = [Vector3::zeros(); N];
        let mut p_com = [Vector3::zeros(); N];
        let mut axis = [Vector3::zeros(); N];
        let mut origin_prev = [Vector3::zeros(); N];
        let (mut w_prev, mut alpha_prev) = (Vector3::zeros(), Vector3::zeros());
        let mut a_prev = -self.gravity * gravity_scale;
        for i in 0..N {
            let (z, o_prev) = if i == 0 {
                (Vector3::z(), Vector3::zeros())
            } else {
                (
                    frames[i - 1].rotation * Vector3::z(),
                    frames[i - 1].translation.vector,
                )
            };
            let o = frames[i].translation.vector;
            let wi = w_prev + qd[i] * z;
            let ai = alpha_prev + qdd[i] * z + qd[i] * w_prev.cross(&z);
            let d = o - o_prev;
            let a_origin = a_prev + ai.cross(&d) + wi.cross(&wi.cross(&d));
            let pc = frames[i].rotation * self.links[i].com + o;
            let r = pc - o;
            a_com[i] = a_origin + ai.cross(&r) + wi.cross(&wi.cross(&r));
            p_com[i] = pc;
            w[i] = wi;
            alpha[i] = ai;
            axis[i] = z;
            origin_prev[i] = o_prev;
            (w_prev, alpha_prev, a_prev) = (wi, ai, a_origin);
        }
        let mut tau = SVector::<f64, N>::zeros();
        let (mut f_next, mut n_next) = (Vector3::zeros(), Vector3::zeros());
        for i in (0..N).rev() {
            let l = &self.links[i];
            let rot = frames[i].rotation.to_rotation_matrix();
            let inertia = rot.matrix() * l.inertia * rot.matrix().transpose();
            let o = frames[i].translation.vector;
            let force = l.mass * a_com[i];
            let f = f_next + force;
            let n = n_next
                + (o - origin_prev[i]).cross(&f_next)
                + (p_com[i] - origin_prev[i]).cross(&force)
                + inertia * alpha[i]
                + w[i].cross(&(inertia * w[i]));
            tau[i] = n.dot(&axis[i]);
            (f_next, n_next) = (f, n);
        }
        tau
    }

    /// The mass matrix `M(q)` (kg·m²).
    pub fn mass_matrix(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        let zero = SVector::<f64, N>::zeros();
        let mut m = SMatrix::<f64, N, N>::zeros();
        for j in 0..N {
            let mut e = zero;
            e[j] = 1.0;
            m.set_column(j, &self.inverse_dynamics(q, &zero, &e, 0.0));
        }
        m
    }

    /// The gravity torque `G(q)` (N·m): what holds the chain still.
    pub fn gravity_torque(&self, q: &SVector<f64, N>) -> SVector<f64, N> {
        let zero = SVector::<f64, N>::zeros();
        self.inverse_dynamics(q, &zero, &zero, 1.0)
    }

    /// The centrifugal and Coriolis torques `h(q, q̇)` (N·m).
    pub fn velocity_torque(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SVector<f64, N> {
        self.inverse_dynamics(q, qd, &SVector::zeros(), 0.0)
    }

    /// Forward dynamics: `q̈` for the joint torques `tau`; NaN if `M` is not
    /// positive definite (bad mass properties).
    pub fn forward_dynamics(
        &self,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        tau: &SVector<f64, N>,
    ) -> SVector<f64, N> {
        let bias = self.inverse_dynamics(q, qd, &SVector::zeros(), 1.0);
        match self.mass_matrix(q).cholesky() {
            Some(c) => c.solve(&(tau - bias)),
            None => SVector::repeat(f64::NAN),
        }
    }

    /// Kinetic energy `½ q̇ᵀ M q̇` (J).
    pub fn kinetic_energy(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> f64 {
        0.5 * qd.dot(&(self.mass_matrix(q) * qd))
    }

    /// Potential energy `−Σ m_i g · p_ci` (J).
    pub fn potential_energy(&self, q: &SVector<f64, N>) -> f64 {
        let frames = self.chain.frames(q);
        (0..N)
            .map(|i| {
                let pc = frames[i].rotation * self.links[i].com + frames[i].translation.vector;
                -self.links[i].mass * self.gravity.dot(&pc)
            })
            .sum()
    }
}

#[cfg(test)]
mod tests;
