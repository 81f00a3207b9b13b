//! Sliding perturbation observer (SPO), eqs 15-19 of 000, one per joint.
//!
//! The observer assumes the decoupled joint model `ẍ = α3 ū + ψ` (eq 14), where
//! `ū` is the new control variable of eq 12 and `ψ` collects everything the
//! nominal model does not: reaction torque, model errors, actuator errors.
//!
//! ## Discretisation
//! The observer is integrated by forward Euler at the control period `dt`.
//! Inside the boundary layer its error dynamics are linear with matrix `A` whose
//! characteristic polynomial is `p³ + a p² + b p + c` (`a = k1/ε0`, `b = k2/ε0`,
//! `c = α3² b`; ERRATA 3). Euler maps it to `I + A·dt`, whose characteristic
//! polynomial is obtained by substituting `p = (z − 1)/dt`; gains are accepted
//! only if both the continuous polynomial (Routh–Hurwitz) and the discrete one
//! (Jury) are stable. For the triple-pole design of eq 34 the discrete poles are
//! `z = 1 − λd·dt`, stable for `λd·dt < 2` and free of ringing for `λd·dt < 1`.

use crate::error::{ControlError, ObserverCondition};
use crate::math::sat;
use crate::JointVector;

/// Longest gap between two samples the observer predicts over (s); a
/// longer one is cut to it. The runtime powers the loop down on a stall far
/// shorter (`max_stall`), so this only keeps an absurd gap finite.
pub const MAX_PREDICTION: f64 = 1.0;

/// Gains of the SPO for `N` joints (eqs 15-19, 34).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpoGains<const N: usize> {
    /// `k1` of eq 15 (rad/s: it multiplies the dimensionless `sat`).
    pub k1: JointVector<N>,
    /// `k2` of eq 16 (rad/s²).
    pub k2: JointVector<N>,
    /// Boundary-layer width `ε0` of eq 19 (rad).
    pub eps0: JointVector<N>,
    /// `α3` of eqs 12-18 (1/s^½: `α3²` has units 1/s).
    pub alpha3: JointVector<N>,
    /// The control period the gains were checked at (s): the longest step
    /// the observer integrates with its correction ([`Spo::propagate`]).
    pub period: f64,
}

impl<const N: usize> SpoGains<N> {
    /// Design from a desired pole `λd` (rad/s) per joint, eq 34 of 000 corrected
    /// to a triple pole (ERRATA 4): `(p + λd)³` gives `k1/ε0 = 3λd`,
    /// `k2/ε0 = 3λd²`, `α3 = sqrt(λd/3)`.
    ///
    /// # Errors
    /// [`ControlError::UnstableObserver`] if `λd` or `ε0` is not positive, or the
    /// poles are too fast for `dt` (`λd·dt ≥ 2`).
    pub fn from_pole(
        lambda_d: JointVector<N>,
        eps0: JointVector<N>,
        dt: f64,
    ) -> Result<Self, ControlError> {
        for j in 0..N {
            positive(j, "lambda_d", lambda_d[j])?;
        }
        let k1 = lambda_d.component_mul(&eps0) * 3.0;
        let k2 = lambda_d.component_mul(&lambda_d).component_mul(&eps0) * 3.0;
        let alpha3 = (lambda_d / 3.0).map(f64::sqrt);
        Self::explicit(k1, k2, eps0, alpha3, dt)
    }

    /// Accept explicit gains after checking stability of the observer
    /// (Routh–Hurwitz on eq 27's denominator, ERRATA 3/5) and of its forward-Euler
    /// discretisation at `dt` (Jury).
    ///
    /// # Errors
    /// [`ControlError::UnstableObserver`] naming the joint and the condition that failed.
    pub fn explicit(
        k1: JointVector<N>,
        k2: JointVector<N>,
        eps0: JointVector<N>,
        alpha3: JointVector<N>,
        dt: f64,
    ) -> Result<Self, ControlError> {
        let g = Self {
            k1,
            k2,
            eps0,
            alpha3,
            period: dt,
        };
        for j in 0..N {
            g.check_joint(j, dt)?;
        }
        Ok(g)
    }

    /// Coefficients `(a, b, c)` of the continuous characteristic polynomial
    /// `p³ + a p² + b p + c` of joint `j` (eq 27's denominator).
    pub fn char_poly(&self, j: usize) -> (f64, f64, f64) {
        let a = self.k1[j] / self.eps0[j];
        let b = self.k2[j] / self.eps0[j];
        (a, b, self.alpha3[j] * self.alpha3[j] * b)
    }

    /// Coefficients `(a2, a1, a0)` of the discrete characteristic polynomial
    /// `z³ + a2 z² + a1 z + a0` of the forward-Euler observer at period `dt`.
    pub fn discrete_char_poly(&self, j: usize, dt: f64) -> (f64, f64, f64) {
        let (a, b, c) = self.char_poly(j);
        let (ad, bd, cd) = (a * dt, b * dt * dt, c * dt * dt * dt);
        (ad - 3.0, 3.0 - 2.0 * ad + bd, ad - bd + cd - 1.0)
    }

    fn check_joint(&self, j: usize, dt: f64) -> Result<(), ControlError> {
        positive(j, "k1", self.k1[j])?;
        positive(j, "k2", self.k2[j])?;
        positive(j, "eps0", self.eps0[j])?;
        positive(j, "alpha3", self.alpha3[j])?;
        let (a, _, _) = self.char_poly(j);
        let alpha3_squared = self.alpha3[j] * self.alpha3[j];
        // Routh-Hurwitz: a·b > c  <=>  a > α3² (b > 0 already checked).
        if alpha3_squared >= a {
            return Err(ControlError::UnstableObserver {
                joint: j,
                condition: ObserverCondition::Alpha3TooLarge {
                    alpha3_squared,
                    k1_over_eps0: a,
                },
            });
        }
        let (a2, a1, a0) = self.discrete_char_poly(j, dt);
        let p = |z: f64| z * z * z + a2 * z * z + a1 * z + a0;
        let jury = [
            p(1.0) > 0.0,
            p(-1.0) < 0.0,
            a0.abs() < 1.0,
            (a0 * a0 - 1.0).abs() > (a0 * a2 - a1).abs(),
        ];
        if let Some(i) = jury.iter().position(|ok| !ok) {
            return Err(ControlError::UnstableObserver {
                joint: j,
                condition: ObserverCondition::DiscreteUnstable {
                    dt,
                    jury_index: i as u8 + 1,
                },
            });
        }
        Ok(())
    }

    /// `R_max` of eq 27 for joint `j`: the peak over frequency of
    /// `|R(jω)|`, `R(p) = p(p + k1/ε0) / (p³ + (k1/ε0)p² + (k2/ε0)p + α3²k2/ε0)`,
    /// the gain from the perturbation `ψ` to the velocity estimation error `x̃2`
    /// (1/s). Design-time only.
    pub fn r_max(&self, j: usize) -> f64 {
        let (a, b, c) = self.char_poly(j);
        let scale = a.max(1e-6);
        (0..=4000)
            .map(|i| scale * 10f64.powf(-4.0 + 8.0 * i as f64 / 4000.0))
            .map(|w| {
                let num = w * (w * w + a * a).sqrt();
                let re = c - a * w * w;
                let im = b * w - w * w * w;
                num / (re * re + im * im).sqrt()
            })
            .fold(0.0, f64::max)
    }
}

fn positive(joint: usize, gain: &'static str, value: f64) -> Result<(), ControlError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ControlError::UnstableObserver {
            joint,
            condition: ObserverCondition::NotPositive { gain, value },
        })
    }
}

/// What the observer knows at the current tick, before it is advanced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpoEstimate<const N: usize> {
    /// Estimated position `x̂1` (rad).
    pub position: JointVector<N>,
    /// Estimated velocity `x̂2` (rad/s).
    pub velocity: JointVector<N>,
    /// Estimated perturbation `ψ̂` of eq 18 (rad/s²).
    pub perturbation: JointVector<N>,
    /// Position estimation error `x̃1 = x̂1 − x1` (rad).
    pub position_error: JointVector<N>,
}

/// Sliding perturbation observer state for `N` joints (eqs 15-18 of 000).
#[derive(Debug, Clone)]
pub struct Spo<const N: usize> {
    gains: SpoGains<N>,
    x1: JointVector<N>,
    x2: JointVector<N>,
    x3: JointVector<N>,
    x1_error: JointVector<N>,
    initialised: bool,
}

impl<const N: usize> Spo<N> {
    /// A new observer; it initialises itself on the first measurement.
    pub fn new(gains: SpoGains<N>) -> Self {
        Self {
            gains,
            x1: JointVector::zeros(),
            x2: JointVector::zeros(),
            x3: JointVector::zeros(),
            x1_error: JointVector::zeros(),
            initialised: false,
        }
    }

    /// The gains in use.
    pub fn gains(&self) -> &SpoGains<N> {
        &self.gains
    }

    /// Use `gains` (eq 34 at another `λd`, checked) from the next
    /// [`advance`](Self::advance) on, keeping `x̂1`, `x̂2` and eq 18's `ψ̂`
    /// (`x̂3 = α3 x̂2 − ψ̂/α3` at the new `α3`): in `(x̂1, x̂2, ψ̂)` eqs 15-18
    /// are `ẋ2 = α3 ū + ψ̂ − k2 s`, `dψ̂/dt = −α3² k2 s`, so the caller keeps
    /// `α3 ū`. A departure from 000 (constant gains): gain scheduling.
    pub fn retune(&mut self, gains: SpoGains<N>) {
        let psi = self.perturbation();
        self.gains = gains;
        for j in 0..N {
            let a3 = gains.alpha3[j];
            self.x3[j] = a3 * self.x2[j] - psi[j] / a3;
        }
    }

    /// Forget all state; the next measurement re-initialises the observer at rest.
    pub fn reset(&mut self) {
        *self = Self::new(self.gains);
    }

    /// Take the measured position `y` (rad) of this tick and return the
    /// estimates. On the first call after construction or [`reset`](Self::reset)
    /// the observer starts at `x̂1 = y`, `x̂2 = 0`, `ψ̂ = 0`.
    pub fn observe(&mut self, y: &JointVector<N>) -> SpoEstimate<N> {
        if !self.initialised {
            self.x1 = *y;
            self.x2 = JointVector::zeros();
            self.x3 = JointVector::zeros();
            self.initialised = true;
        }
        self.x1_error = self.x1 - y;
        SpoEstimate {
            position: self.x1,
            velocity: self.x2,
            perturbation: self.perturbation(),
            position_error: self.x1_error,
        }
    }

    /// Eq 18: `ψ̂ = α3 (α3 x̂2 − x̂3)` (rad/s²).
    pub fn perturbation(&self) -> JointVector<N> {
        let a = &self.gains.alpha3;
        a.component_mul(&(a.component_mul(&self.x2) - self.x3))
    }

    /// Advance the observer from the previous sample to the next one, `dt`
    /// (s) of true time apart, with the control variable `ū` that was applied
    /// meanwhile (eqs 15-17).
    ///
    /// A step up to the design period ([`SpoGains::period`]) is one
    /// [`advance`](Self::advance). A longer one (the loop was late: a host
    /// stall froze it while the actuators held `ū`) is one `advance` of a
    /// period, the correction of the last sample applied over the time it
    /// stands for, then a prediction on the model over the rest of the gap,
    /// with `ψ̂` held ([`predict`](Self::predict)): no sample arrived there,
    /// so there is nothing to correct with. Two ways that fail:
    /// * integrating the gap as one nominal period (the observer's old
    ///   clamped step) leaves `x̂1` behind the joint by the whole gap's
    ///   motion; at the next sample `x̃1` is that lag, and the observer reads
    ///   it as a perturbation: after a 50 ms freeze of the follower at
    ///   10°/s, `x̃1` is 0.5 of `ε0` and `ψ̂` takes a kick of `k2/ε0·x̃1·dt`
    ///   that `τ̂_e = −J_n ψ̂` turns into hundreds of N·m on link 2 (the kick
    ///   that drove the leader's link 2 past its 286.5°/s limit);
    /// * one Euler step over the whole gap leaves the unit circle (the poles
    ///   are `1 − λd·dt`, unstable for `λd·dt > 2`: 33 ms at λd = 60 rad/s),
    ///   and applies the correction `k1 sat(x̃1)` of one sample over the gap.
    ///
    /// Gaps are cut to [`MAX_PREDICTION`]; a loop that late has powered down.
    pub fn propagate(&mut self, ubar: &JointVector<N>, dt: f64) {
        let h = dt.min(self.gains.period);
        self.advance(ubar, h);
        let gap = (dt - h).min(MAX_PREDICTION);
        if gap > 0.0 {
            self.predict(ubar, gap);
        }
    }

    /// The model's prediction over `t` (s) with `ū` held and no correction:
    /// `ẋ1 = x2`, `ẋ2 = α3 ū + ψ̂` (eqs 15-16 with `sat(x̃1)` taken as 0,
    /// integrated exactly for constant `ψ̂`). Without the correction, eqs 17-18
    /// give `dψ̂/dt = α3(α3 ẋ2 − ẋ3) = 0`: `ψ̂` stays where the last sample left
    /// it, and `x̂3 = α3 x̂2 − ψ̂/α3` keeps it so.
    pub fn predict(&mut self, ubar: &JointVector<N>, t: f64) {
        let psi = self.perturbation();
        for j in 0..N {
            let a3 = self.gains.alpha3[j];
            let accel = a3 * ubar[j] + psi[j];
            self.x1[j] += t * self.x2[j] + 0.5 * accel * t * t;
            self.x2[j] += t * accel;
            self.x3[j] = a3 * self.x2[j] - psi[j] / a3;
        }
    }

    /// Advance the observer over one period `dt` (s) with the control variable
    /// `ū` applied during it (forward Euler of eqs 15-17, with `sat` of eq 19
    /// on the error taken at [`observe`](Self::observe)).
    pub fn advance(&mut self, ubar: &JointVector<N>, dt: f64) {
        let g = &self.gains;
        let psi = self.perturbation();
        for j in 0..N {
            let s = sat(self.x1_error[j], g.eps0[j]);
            let a3 = g.alpha3[j];
            let dx1 = self.x2[j] - g.k1[j] * s;
            let dx2 = a3 * ubar[j] - g.k2[j] * s + psi[j];
            let dx3 = a3 * a3 * (ubar[j] + a3 * self.x2[j] - self.x3[j]);
            self.x1[j] += dt * dx1;
            self.x2[j] += dt * dx2;
            self.x3[j] += dt * dx3;
        }
    }
}

#[cfg(test)]
mod tests;
