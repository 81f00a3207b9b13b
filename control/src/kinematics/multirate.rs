//! The multi-rate loop of 001 §4.1.1: a fast loop (1 kHz: encoders, filtered
//! derivatives, control force, torques through the Jacobians) and a slow loop
//! (200 Hz) that recomputes the Jacobians and their transposes from the most
//! recent joint angles. [`SlowHold`] runs the slow computation on every
//! `k`-th fast tick (`k = f_fast / f_slow`, 5 by default) and serves the held
//! result in between; [`CrsJacobian`] is what the slow loop computes for the
//! CRS A465 (the Jacobian, its damped inverse and damped inverse transpose by
//! the rule of [`super::dls`]), and
//! [`super::pantograph::jacobian::PantographJacobian`] the master's.

use super::crs_a465::{chain, Joints};
use super::dls::Damping;
use crate::error::{check_range, ControlError};
use nalgebra::{SMatrix, SVector};

/// Loop rates (Hz).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rates {
    /// Fast loop (Hz). Default 1000 (001 §4.1).
    pub fast_hz: f64,
    /// Slow loop (Hz), a whole fraction of the fast one. Default 200.
    pub slow_hz: f64,
}

impl Default for Rates {
    fn default() -> Self {
        Self {
            fast_hz: 1000.0,
            slow_hz: 200.0,
        }
    }
}

impl Rates {
    /// Fast ticks per slow tick, `k = f_fast / f_slow`.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] when a rate is not positive, the slow
    /// loop is faster than the fast one, or the ratio is not a whole number
    /// (to 1e-9).
    pub fn divider(&self) -> Result<u32, ControlError> {
        let fast = check_range(usize::MAX, "fast_hz", self.fast_hz, 1e-3, 1e6)?;
        let slow = check_range(usize::MAX, "slow_hz", self.slow_hz, 1e-3, fast)?;
        let k = fast / slow;
        let whole = k.round();
        if (k - whole).abs() > 1e-9 * k {
            return Err(ControlError::OutOfRange {
                joint: usize::MAX,
                name: "fast_hz / slow_hz (must be a whole number)",
                value: k,
                min: whole,
                max: whole,
            });
        }
        Ok(whole as u32)
    }
}

/// A value recomputed on every `k`-th fast tick and held in between.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlowHold<T> {
    every: u32,
    phase: u32,
    held: Option<T>,
}

impl<T> SlowHold<T> {
    /// A holder for the rates `rates`; the first tick computes.
    ///
    /// # Errors
    /// As [`Rates::divider`].
    pub fn new(rates: &Rates) -> Result<Self, ControlError> {
        Ok(Self {
            every: rates.divider()?,
            phase: 0,
            held: None,
        })
    }

    /// Fast ticks per slow tick.
    pub fn every(&self) -> u32 {
        self.every
    }

    /// Forget the held value: the next tick computes.
    pub fn reset(&mut self) {
        self.phase = 0;
        self.held = None;
    }

    /// Whether the next [`Self::tick`] runs the slow computation.
    pub fn due(&self) -> bool {
        self.phase == 0 || self.held.is_none()
    }

    /// One fast tick: on a slow tick (the first, then every `k`-th) `compute`
    /// runs and its result is held; the held value is returned.
    pub fn tick(&mut self, compute: impl FnOnce() -> T) -> &T {
        if self.due() {
            self.held = None;
            self.phase = 0;
        }
        self.phase = (self.phase + 1) % self.every;
        self.held.get_or_insert_with(compute)
    }

    /// The held value, if any slow tick has run.
    pub fn held(&self) -> Option<&T> {
        self.held.as_ref()
    }
}

/// The CRS A465's slow-loop products at one configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrsJacobian {
    /// The geometric Jacobian (eqs 2.4-2.5), rows `[v; ω]`.
    pub jacobian: SMatrix<f64, 6, 6>,
    /// Damped `J⁻¹ = Jᵀ (J Jᵀ + λ² I)⁻¹` ([`super::dls::joint_rates`] as a matrix).
    pub damped_inverse: SMatrix<f64, 6, 6>,
    /// Damped `J^{−T} = (J Jᵀ + λ² I)⁻¹ J` ([`super::dls::wrench`] as a matrix).
    pub damped_inverse_transpose: SMatrix<f64, 6, 6>,
}

impl CrsJacobian {
    /// All three at the joints `q` with the damping rule `damping`; NaN only
    /// for a non-finite `q`.
    pub fn at(q: &Joints, damping: &Damping) -> Self {
        let j = chain().jacobian(q);
        let lambda2 = damping.lambda_squared(j.singular_values().min());
        let gram = j * j.transpose() + SMatrix::<f64, 6, 6>::identity() * lambda2;
        let inv = gram
            .cholesky()
            .map(|c| c.inverse())
            .unwrap_or(SMatrix::repeat(f64::NAN));
        Self {
            jacobian: j,
            damped_inverse: j.transpose() * inv,
            damped_inverse_transpose: inv * j,
        }
    }

    /// `τ = Jᵀ F` for the wrench `F = [f; m]`.
    pub fn torques(&self, wrench: &SVector<f64, 6>) -> Joints {
        self.jacobian.transpose() * wrench
    }

    /// Damped joint rates for the twist `v`.
    pub fn joint_rates(&self, twist: &SVector<f64, 6>) -> Joints {
        self.damped_inverse * twist
    }

    /// Damped wrench that the joint torques `tau` balance.
    pub fn wrench(&self, tau: &Joints) -> SVector<f64, 6> {
        self.damped_inverse_transpose * tau
    }

    /// The force at the tool point, with no moment there (a point contact),
    /// that best balances the joint torques `tau`: the least-squares
    /// `f = (J_v J_vᵀ + λ² I)⁻¹ J_v τ`, `J_v` the translational rows, damped
    /// by `damping`'s rule on `J_v`'s smallest singular value. Six torques
    /// for three unknowns: an error on one joint's torque is spread instead
    /// of being read as a moment and a force. Not cached by the slow loop
    /// (a 3×3 solve per call). NaN only for a non-finite Jacobian.
    pub fn point_force(&self, tau: &Joints, damping: &Damping) -> nalgebra::Vector3<f64> {
        let jv = self.jacobian.fixed_rows::<3>(0).into_owned();
        let lambda2 = damping.lambda_squared(jv.singular_values().min());
        let gram = jv * jv.transpose() + nalgebra::Matrix3::identity() * lambda2;
        gram.cholesky()
            .map_or(nalgebra::Vector3::repeat(f64::NAN), |c| {
                c.solve(&(jv * tau))
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::dls;

    const D: Damping = Damping {
        threshold: 0.02,
        max: 0.05,
    };

    #[test]
    fn default_rates_recompute_every_fifth_tick() {
        let mut hold = SlowHold::<u32>::new(&Rates::default()).unwrap();
        assert_eq!(hold.every(), 5);
        let mut computed_at = [0u32; 200];
        let mut n = 0;
        for tick in 0..1000u32 {
            let v = *hold.tick(|| {
                computed_at[n] = tick;
                n += 1;
                tick
            });
            assert_eq!(
                v,
                tick - tick % 5,
                "tick {tick} serves the value of the last slow tick"
            );
        }
        assert_eq!(n, 200);
        assert!(computed_at
            .iter()
            .enumerate()
            .all(|(i, t)| *t == 5 * i as u32));
        hold.reset();
        assert!(hold.due());
    }

    #[test]
    fn rates_must_divide() {
        assert_eq!(
            Rates {
                fast_hz: 1000.0,
                slow_hz: 1000.0
            }
            .divider()
            .unwrap(),
            1
        );
        assert!(Rates {
            fast_hz: 1000.0,
            slow_hz: 300.0
        }
        .divider()
        .is_err());
        assert!(Rates {
            fast_hz: 100.0,
            slow_hz: 200.0
        }
        .divider()
        .is_err());
    }

    #[test]
    fn the_fast_loop_uses_the_held_jacobian() {
        // The arm moves every fast tick; the torques for a fixed wrench are
        // those of the Jacobian at the last slow tick's angles, not the
        // current ones.
        let rates = Rates {
            fast_hz: 1000.0,
            slow_hz: 250.0,
        };
        let mut hold = SlowHold::<CrsJacobian>::new(&rates).unwrap();
        let f = SVector::<f64, 6>::from([10.0, -5.0, 3.0, 0.5, 0.2, -0.1]);
        let q_at = |k: u32| {
            Joints::from([0.1, 0.3, 0.5, 0.2, 0.8, -0.4]) + Joints::repeat(0.01 * k as f64)
        };
        for k in 0..40u32 {
            let q = q_at(k);
            let tau = hold.tick(|| CrsJacobian::at(&q, &D)).torques(&f);
            let slow = q_at(k - k % 4);
            let expected = chain().jacobian(&slow).transpose() * f;
            assert!((tau - expected).norm() < 1e-12, "tick {k}");
            if k % 4 != 0 {
                let current = chain().jacobian(&q).transpose() * f;
                assert!(
                    (tau - current).norm() > 1e-6,
                    "tick {k} used the current angles"
                );
            }
        }
    }

    #[test]
    fn a_point_force_comes_back_from_its_joint_torques() {
        let q = Joints::from([0.1, 0.4, 0.6, 0.2, 0.8, -0.4]);
        let held = CrsJacobian::at(&q, &D);
        let f = nalgebra::Vector3::new(3.0, -2.0, 20.0);
        let w = SVector::<f64, 6>::from([f.x, f.y, f.z, 0.0, 0.0, 0.0]);
        let tau = held.torques(&w);
        assert!((held.point_force(&tau, &D) - f).norm() < 1e-9);
    }

    #[test]
    fn held_inverses_are_the_damped_least_squares_of_dls() {
        let v = SVector::<f64, 6>::from([0.1, -0.05, 0.02, 0.3, 0.0, -0.1]);
        for t5 in [0.8, 1e-3, 0.0] {
            let q = Joints::from([0.1, 0.3, 0.5, 0.2, t5, -0.4]);
            let held = CrsJacobian::at(&q, &D);
            let j = chain().jacobian(&q);
            assert!(
                (held.joint_rates(&v) - dls::joint_rates(&j, &v, &D)).norm() < 1e-9,
                "θ5 = {t5}"
            );
            assert!(
                (held.wrench(&v) - dls::wrench(&j, &v, &D)).norm() < 1e-9,
                "θ5 = {t5}"
            );
        }
    }
}
