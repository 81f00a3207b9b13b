//! Wave variables (001 §1.5.5, eqs 1.8, 4.4-4.5, Tables 1.3 and 4.4).
//!
//! The master encodes its velocity `ẋ_m` and the wave `v_m` it receives into
//! the force it renders `F_md` and the wave it sends `u_m`; the slave encodes
//! the force its local controller applies `F_s` and the wave `v_s` it
//! receives into its desired velocity `ẋ_sd` and the wave it sends `u_s`;
//! `v_m(t) = u_s(t − T)`, `v_s(t) = u_m(t − T)`. With
//! `u_m = A F_m + B ẋ_m`, `v_m = C F_m − D ẋ_m` (and the mirror at the slave)
//! the power through each port is the difference of two wave powers,
//! `F·ẋ = ½(uᵀu − vᵀv)`, so whatever the delay the channel can only store
//! or lose energy: the energy it has delivered never exceeds what it was given
//! (ERRATA 5 of 001; proved for this code by the tests below).
//!
//! * [`WaveTransform::impedance`]: one wave per joint with wave impedance `b`
//!   (`A = 1/√(2b)`, eq 1.8, the form 001 implements in §4.4).
//! * [`WaveTransform::matrix`]: the n-DOF family of Table 1.3 from a
//!   nonsingular `A`, a skew-symmetric `S` and an orthogonal `Q`. Table 1.3
//!   prints `D = 0.5 (I − S) A^{−T}`; that satisfies the power identity only for
//!   `Q = I`. The identity `AᵀB + CᵀD = I` with `C = Q A` needs
//!   `D = 0.5 Q (I − S) A^{−T}` (the whole outgoing wave rotated by `Q`), which
//!   is what this code takes; the test `matrix_family_preserves_power` checks
//!   it for random `A`, `S`, `Q`.
//! * [`WaveMaster`], [`WaveSlave`]: eqs 4.4 and 4.5 with the low-pass filter
//!   on each outgoing wave that 001 adds (its Table 4.4 gives the filters'
//!   "cut-off frequency" `τ`, used here as `1/(1 + s/ω_c)` with `ω_c = τ` in
//!   rad/s: read as a time constant, 20 s, the filter would block the motion).
//!   A filter of gain ≤ 1 only removes wave energy, so the filtered channel
//!   stays passive ([`super::filter`]).

use super::filter::LowPass;
use crate::error::{check_range, ControlError};
use crate::JointVector;
use nalgebra::SMatrix;

/// The matrices of one wave transformation (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaveTransform<const N: usize> {
    a: SMatrix<f64, N, N>,
    b: SMatrix<f64, N, N>,
    d: SMatrix<f64, N, N>,
    /// `C⁻¹ = A⁻¹ Qᵀ`.
    c_inv: SMatrix<f64, N, N>,
    c: SMatrix<f64, N, N>,
    b_inv: SMatrix<f64, N, N>,
}

impl<const N: usize> WaveTransform<N> {
    /// One independent wave per joint with impedance `b` (eq 1.8 of 001):
    /// `u_m = (F_m + b ẋ_m)/√(2b)`, `v_m = (F_m − b ẋ_m)/√(2b)`. Units: N·m·s/rad
    /// for a revolute joint, N·s/m for a Cartesian translation.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for an impedance that is not finite and > 0.
    pub fn impedance(b: &JointVector<N>) -> Result<Self, ControlError> {
        let mut a = SMatrix::zeros();
        for j in 0..N {
            check_range(j, "wave impedance b", b[j], f64::MIN_POSITIVE, 1e9)?;
            a[(j, j)] = 1.0 / (2.0 * b[j]).sqrt();
        }
        Self::matrix(a, SMatrix::zeros(), SMatrix::identity())
    }

    /// The n-DOF family of Table 1.3 of 001 (with `D` as argued in the module
    /// documentation): `B = ½(I + S)A^{−T}`, `C = Q A`, `D = ½ Q (I − S) A^{−T}`.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] naming `A` (singular), `S` (not skew-symmetric)
    /// or `Q` (not orthogonal), with the offending residual as the value.
    pub fn matrix(
        a: SMatrix<f64, N, N>,
        s: SMatrix<f64, N, N>,
        q: SMatrix<f64, N, N>,
    ) -> Result<Self, ControlError> {
        let not_finite = |m: &SMatrix<f64, N, N>| m.iter().any(|v| !v.is_finite());
        if not_finite(&a) || not_finite(&s) || not_finite(&q) {
            return Err(ControlError::OutOfRange {
                joint: usize::MAX,
                name: "wave matrices A, S, Q (finite)",
                value: f64::NAN,
                min: f64::MIN,
                max: f64::MAX,
            });
        }
        let skew = (s + s.transpose()).abs().max();
        check_range(usize::MAX, "wave matrix S: |S + Sᵀ|", skew, 0.0, 1e-9)?;
        let orth = (q.transpose() * q - SMatrix::<f64, N, N>::identity())
            .abs()
            .max();
        check_range(usize::MAX, "wave matrix Q: |QᵀQ − I|", orth, 0.0, 1e-9)?;
        let a_inv = a.try_inverse().ok_or(ControlError::OutOfRange {
            joint: usize::MAX,
            name: "wave matrix A (singular)",
            value: 0.0,
            min: f64::MIN_POSITIVE,
            max: f64::MAX,
        })?;
        let i = SMatrix::<f64, N, N>::identity();
        let a_inv_t = a_inv.transpose();
        let b = 0.5 * (i + s) * a_inv_t;
        let d = 0.5 * q * (i - s) * a_inv_t;
        let c = q * a;
        let b_inv = b.try_inverse().ok_or(ControlError::OutOfRange {
            joint: usize::MAX,
            name: "wave matrix B = ½(I + S)A^{−T} (singular)",
            value: 0.0,
            min: f64::MIN_POSITIVE,
            max: f64::MAX,
        })?;
        Ok(Self {
            a,
            b,
            d,
            c_inv: a_inv * q.transpose(),
            c,
            b_inv,
        })
    }

    /// Master side, eq 4.4 of 001 before the filter: from `ẋ_m` and the
    /// received `v_m`, the force to render `F_md` and the unfiltered outgoing
    /// wave `u_m` (`F_md = b ẋ_m + √(2b) v_m`, `u_m = √(2b) ẋ_m + v_m` per joint).
    pub fn master(
        &self,
        velocity: &JointVector<N>,
        v: &JointVector<N>,
    ) -> (JointVector<N>, JointVector<N>) {
        let force = self.c_inv * (v + self.d * velocity);
        let u = self.a * force + self.b * velocity;
        (force, u)
    }

    /// Slave side, eq 4.5 of 001 before the filter: from the slave force `F_s`
    /// and the received `v_s`, the desired velocity `ẋ_sd` and the unfiltered
    /// outgoing wave `u_s` (`ẋ_sd = √(2/b) v_s − F_s/b`, `u_s = √(2/b) F_s − v_s`).
    pub fn slave(
        &self,
        force: &JointVector<N>,
        v: &JointVector<N>,
    ) -> (JointVector<N>, JointVector<N>) {
        let velocity = self.b_inv * (v - self.a * force);
        let u = self.c * force - self.d * velocity;
        (velocity, u)
    }

    /// The master's forward encoding, eq 1.8: `(u_m, v_m)` of a port state.
    pub fn encode(
        &self,
        force: &JointVector<N>,
        velocity: &JointVector<N>,
    ) -> (JointVector<N>, JointVector<N>) {
        (
            self.a * force + self.b * velocity,
            self.c * force - self.d * velocity,
        )
    }
}

/// What the master half of the wave scheme computes per tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MasterWaves<const N: usize> {
    /// Force (torque) to render on the master `F_md`, opposing the operator (N or N·m).
    pub force: JointVector<N>,
    /// Outgoing wave `u_m`, filtered (√W).
    pub wave: JointVector<N>,
}

/// What the slave half of the wave scheme computes per tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlaveWaves<const N: usize> {
    /// Desired slave velocity `ẋ_sd` (rad/s or m/s).
    pub velocity: JointVector<N>,
    /// Force (torque) the slave's local controller applies `F_s` (N or N·m).
    pub force: JointVector<N>,
    /// Outgoing wave `u_s`, filtered (√W).
    pub wave: JointVector<N>,
}

/// The master half: eq 4.4 with a low-pass filter on `u_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaveMaster<const N: usize> {
    transform: WaveTransform<N>,
    filter: LowPass<N>,
}

impl<const N: usize> WaveMaster<N> {
    /// With the filter's cut-off per joint (rad/s; `∞` for none).
    pub fn new(transform: WaveTransform<N>, cutoff: JointVector<N>) -> Self {
        Self {
            transform,
            filter: LowPass::new(cutoff),
        }
    }

    /// Back to rest (no wave in the filter).
    pub fn reset(&mut self) {
        self.filter.reset();
    }

    /// One tick from the master velocity and the wave received this tick.
    pub fn step(
        &mut self,
        velocity: &JointVector<N>,
        v: &JointVector<N>,
        dt: f64,
    ) -> MasterWaves<N> {
        let (force, u) = self.transform.master(velocity, v);
        MasterWaves {
            force,
            wave: self.filter.step(&u, dt),
        }
    }
}

/// The slave half: eq 4.5 with a low-pass filter on `u_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaveSlave<const N: usize> {
    transform: WaveTransform<N>,
    filter: LowPass<N>,
}

impl<const N: usize> WaveSlave<N> {
    /// With the filter's cut-off per joint (rad/s; `∞` for none).
    pub fn new(transform: WaveTransform<N>, cutoff: JointVector<N>) -> Self {
        Self {
            transform,
            filter: LowPass::new(cutoff),
        }
    }

    /// Back to rest.
    pub fn reset(&mut self) {
        self.filter.reset();
    }

    /// One tick from the slave controller's force and the wave received this
    /// tick, the force given (computed before the wave arrived).
    pub fn step(&mut self, force: &JointVector<N>, v: &JointVector<N>, dt: f64) -> SlaveWaves<N> {
        let (velocity, u) = self.transform.slave(force, v);
        SlaveWaves {
            velocity,
            force: *force,
            wave: self.filter.step(&u, dt),
        }
    }

    /// One tick with the slave's local controller solved together with the
    /// transform: the controller is affine in the desired velocity this tick,
    /// `F_s = diag(gain) ẋ_sd + offset` (for eq 4.3's PI on `ẋ_sd − ẋ_s`:
    /// `gain = K_pi + K_i dt`, `offset = K_i ∫ₖ₋₁ − gain ẋ_s`), and eq 4.5's
    /// `ẋ_sd = B⁻¹(v_s − A F_s)` is solved for both at once.
    ///
    /// Why: computing `F_s` from the previous tick's `ẋ_sd` puts one tick of
    /// delay inside the slave's damping, which at the Nyquist frequency
    /// generates energy (`−K_pi ẋ²` per tick) that a lossless channel
    /// reflects back undamped; against a blocked slave that diverges.
    pub fn step_affine(
        &mut self,
        gain: &JointVector<N>,
        offset: &JointVector<N>,
        v: &JointVector<N>,
        dt: f64,
    ) -> SlaveWaves<N> {
        let t = &self.transform;
        let g = SMatrix::<f64, N, N>::from_diagonal(gain);
        let lhs = SMatrix::<f64, N, N>::identity() + t.b_inv * t.a * g;
        let rhs = t.b_inv * (v - t.a * offset);
        // `I + B⁻¹ A G` is invertible for G ≥ 0 with the diagonal (and any
        // positive) A; a singular one would make the velocity NaN, which the
        // station's command check refuses.
        let velocity = lhs
            .try_inverse()
            .map_or(JointVector::repeat(f64::NAN), |inv| inv * rhs);
        let force = g * velocity + offset;
        let (_, u) = t.slave(&force, v);
        SlaveWaves {
            velocity,
            force,
            wave: self.filter.step(&u, dt),
        }
    }
}

/// Table 4.4 of 001 in SI for the six Cartesian DOF (x, y, z, φ, θ, ψ):
/// `(b, master cut-off, slave cut-off)`. The table's translational `b = 1`
/// is in its velocity unit of cm/s (Table 4.2), i.e. 1 N·s/cm = 100 N·s/m; the
/// rotational `b = 2000` N·m·s/rad is taken as printed. The slave's rotational
/// filters are "n/a": no filter (`∞`).
pub fn table4_4() -> (JointVector<6>, JointVector<6>, JointVector<6>) {
    let inf = f64::INFINITY;
    (
        JointVector::<6>::from([100.0, 100.0, 100.0, 2000.0, 2000.0, 2000.0]),
        JointVector::<6>::from([20.0, 20.0, 20.0, 8.0, 8.0, 8.0]),
        JointVector::<6>::from([20.0, 20.0, 20.0, inf, inf, inf]),
    )
}

#[cfg(test)]
mod tests;
