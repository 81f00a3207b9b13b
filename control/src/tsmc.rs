//! Terminal sliding mode control on the observer's estimates (eqs 5, 9, 25-30, 39 of 000).
//!
//! With `ê = x̂1 − x_d` and the measurable derivative
//! `ê̇ = x̂̇1 − ẋ_d = x̂2 − k1·sat(x̃1) − ẋ_d` (eq 15), the estimated sliding
//! variable is (eq 39; eq 25 is the same, ERRATA 2)
//!
//! `ŝ = ê̇ + β |ê|^r sign(ê)`.
//!
//! Differentiating and substituting eqs 15-16 gives, inside the observer's
//! boundary layer,
//! `ŝ̇ = α3 ū + ψ̂ − ẍ_d − (k2/ε0 − (k1/ε0)²) x̃1 + β r |ê|^{r−1} ê̇ − (k1/ε0) x̃2`.
//! The law of eq 28 cancels every measurable
//! term and imposes the reaching law of eq 26 on the rest:
//!
//! `α3 ū = ẍ_d − ψ̂ + k2 sat(x̃1) − [inside layer] (k1/ε0)² x̃1
//!         − β r max(|ê|, Δ)^{r−1} ê̇ − K_sw·sw(ŝ) − η3 |ŝ|^r sign(ŝ)`
//!
//! where `K_sw = Γ·R_max·(k1/ε0)` bounds the unmeasurable residual
//! `(k1/ε0) x̃2` (eqs 26-27). Readings taken:
//! * eq 28 prints `−ψ̂̇`; the cancellation needs `−ψ̂` (as eqs 30, 43, 49 print it);
//! * only `ŝ` is measurable, so `ŝ` replaces `s` everywhere (ERRATA 6);
//! * outside the layer `sat` is constant, so only `k2·sign(x̃1)` is cancelled;
//! * eq 9's three cases are replaced by the continuous
//!   `max(|ê|, Δ)^{r−1}`, which equals eq 9 away from `ê = 0`, uses `|Δ|^{r−1}`
//!   near it (eq 29), and gives zero when `ê̇ = 0` (eq 30);
//! * `sw(ŝ)` is `sign(ŝ)` (eq 26) or, with a boundary layer `φ > 0`,
//!   `sat(ŝ/φ)` against chattering.
//!
//! Without the terminal term ([`Tsmc::linear`], the `smcspo` baseline) the
//! same law is taken with `r = 1`: `ŝ = ê̇ + β ê`, the singular term becomes
//! `β ê̇` and the reaching law `−K_sw·sw(ŝ) − η3 ŝ`.

use crate::error::{check_range, ControlError};
use crate::math::{sat, sig_pow};
use crate::spo::{SpoEstimate, SpoGains};
use crate::JointVector;

/// Tunables of the terminal sliding mode law, per joint. Not given in 000
/// (ERRATA 5); defaults are chosen and justified in `configs/`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TsmcGains<const N: usize> {
    /// `β` of eq 39 (rad^(1−r)/s), > 0.
    pub beta: JointVector<N>,
    /// Terminal exponent `r`, 0 < r < 1 (also used in the reaching law).
    pub r: JointVector<N>,
    /// `Δ` of eq 9 (rad): where `|ê|^{r−1}` stops growing, > 0.
    pub delta: JointVector<N>,
    /// `η3` of eq 26 ((rad/s)^(1−r)/s), ≥ 0.
    pub eta3: JointVector<N>,
    /// `Γ` of eq 26: bound of the perturbation amplitude (rad/s²), ≥ 0.
    pub gamma: JointVector<N>,
    /// Boundary layer `φ` on `ŝ` (rad/s); 0 means pure `sign` as in eq 26.
    pub boundary_layer: JointVector<N>,
}

impl<const N: usize> TsmcGains<N> {
    /// Check ranges.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for the first parameter out of range.
    pub fn validate(&self) -> Result<(), ControlError> {
        for j in 0..N {
            check_range(j, "beta", self.beta[j], 1e-9, 1e6)?;
            check_range(j, "r", self.r[j], 1e-3, 0.999)?;
            check_range(j, "delta", self.delta[j], 1e-12, 1.0)?;
            check_range(j, "eta3", self.eta3[j], 0.0, 1e6)?;
            check_range(j, "gamma", self.gamma[j], 0.0, 1e9)?;
            check_range(j, "boundary_layer", self.boundary_layer[j], 0.0, 1e6)?;
        }
        Ok(())
    }
}

/// Desired trajectory for the tracking law (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference<const N: usize> {
    /// `x_d` (rad).
    pub position: JointVector<N>,
    /// `ẋ_d` (rad/s).
    pub velocity: JointVector<N>,
    /// `ẍ_d` (rad/s²).
    pub acceleration: JointVector<N>,
}

/// Output of [`Tsmc::control`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TsmcOutput<const N: usize> {
    /// New control variable `ū` of eq 12 (units such that `α3 ū` is rad/s²).
    pub ubar: JointVector<N>,
    /// Estimated sliding variable `ŝ` (rad/s).
    pub sliding: JointVector<N>,
    /// Estimated tracking error `ê = x̂1 − x_d` (rad).
    pub error: JointVector<N>,
}

/// Terminal sliding mode controller (stateless apart from its gains).
#[derive(Debug, Clone)]
pub struct Tsmc<const N: usize> {
    gains: TsmcGains<N>,
    switching_gain: JointVector<N>,
    terminal: bool,
    /// The boundary layer in use (rad/s): `gains.boundary_layer` unless
    /// widened by [`Tsmc::set_boundary_layer`].
    layer: JointVector<N>,
}

impl<const N: usize> Tsmc<N> {
    /// Build the law for observer gains `spo` at control period `dt` (s);
    /// computes `K_sw = Γ R_max k1/ε0`.
    ///
    /// Inside the boundary layer the switching term is a gain `K_sw/φ` (1/s) on
    /// `ŝ`; sampled at `dt` it is stable only for `K_sw·dt/φ < 2`. A layer is
    /// accepted if `K_sw·dt/φ ≤ 0.5` (no ringing), otherwise refused with the
    /// smallest layer that would do.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] if a gain is out of range or the boundary
    /// layer is too thin for `dt`.
    pub fn new(gains: TsmcGains<N>, spo: &SpoGains<N>, dt: f64) -> Result<Self, ControlError> {
        gains.validate()?;
        let switching_gain =
            JointVector::from_fn(|j, _| gains.gamma[j] * spo.r_max(j) * spo.k1[j] / spo.eps0[j]);
        for j in 0..N {
            let phi = gains.boundary_layer[j];
            let min = switching_gain[j] * dt / 0.5;
            if switching_gain[j] > 0.0 && phi < min {
                return Err(ControlError::OutOfRange {
                    joint: j,
                    name: "boundary_layer",
                    value: phi,
                    min,
                    max: f64::INFINITY,
                });
            }
        }
        Ok(Self {
            layer: gains.boundary_layer,
            gains,
            switching_gain,
            terminal: true,
        })
    }

    /// The same law without the terminal term (`r = 1` in eqs 39 and 26):
    /// sliding mode control with the SPO, the `smcspo` baseline.
    pub fn linear(mut self) -> Self {
        self.terminal = false;
        self
    }

    /// Use the boundary layer `phi` (rad/s) on `ŝ` from the next
    /// [`Tsmc::control`] on, per joint; a value below the layer the law was
    /// built and checked with (`TsmcGains::boundary_layer`), or not finite,
    /// gives that layer. Only widening is allowed: a wider layer lowers the
    /// switching term's gain `K_sw/φ` inside it, so the sampled-stability
    /// check of [`Tsmc::new`] holds for every accepted value.
    pub fn set_boundary_layer(&mut self, phi: &JointVector<N>) {
        for j in 0..N {
            let min = self.gains.boundary_layer[j];
            self.layer[j] = if phi[j].is_finite() && phi[j] > min {
                phi[j]
            } else {
                min
            };
        }
    }

    /// The boundary layer in use (rad/s).
    pub fn boundary_layer(&self) -> &JointVector<N> {
        &self.layer
    }

    /// Switching gain `K_sw = Γ R_max (k1/ε0)` of eq 26 per joint (rad/s²).
    pub fn switching_gain(&self) -> &JointVector<N> {
        &self.switching_gain
    }

    /// Eqs 28-30 (see the module docs for the readings taken).
    pub fn control(
        &self,
        spo: &SpoGains<N>,
        est: &SpoEstimate<N>,
        reference: &Reference<N>,
    ) -> TsmcOutput<N> {
        let g = &self.gains;
        let mut out = TsmcOutput {
            ubar: JointVector::zeros(),
            sliding: JointVector::zeros(),
            error: JointVector::zeros(),
        };
        for j in 0..N {
            let a = spo.k1[j] / spo.eps0[j];
            let x1e = est.position_error[j];
            let s1 = sat(x1e, spo.eps0[j]);
            let inside = x1e.abs() < spo.eps0[j];
            let e = est.position[j] - reference.position[j];
            let ed = est.velocity[j] - spo.k1[j] * s1 - reference.velocity[j];
            let (s, singular) = if self.terminal {
                let s = ed + g.beta[j] * sig_pow(e, g.r[j]);
                (
                    s,
                    g.beta[j] * g.r[j] * e.abs().max(g.delta[j]).powf(g.r[j] - 1.0) * ed,
                )
            } else {
                (ed + g.beta[j] * e, g.beta[j] * ed)
            };
            let reach = if self.terminal {
                g.eta3[j] * sig_pow(s, g.r[j])
            } else {
                g.eta3[j] * s
            };
            let sw = if self.layer[j] > 0.0 {
                sat(s, self.layer[j])
            } else {
                crate::math::sign(s)
            };
            let layer_term = if inside { a * a * x1e } else { 0.0 };
            let accel = reference.acceleration[j] - est.perturbation[j] + spo.k2[j] * s1
                - layer_term
                - singular
                - self.switching_gain[j] * sw
                - reach;
            out.ubar[j] = accel / spo.alpha3[j];
            out.sliding[j] = s;
            out.error[j] = e;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;

    #[test]
    fn the_boundary_layer_widens_on_request_and_never_narrows_below_the_checked_one() {
        let dt = 1e-3;
        let spo = SpoGains::from_pole(Vector1::new(60.0), Vector1::new(0.0035), dt).unwrap();
        let g = TsmcGains {
            beta: Vector1::new(10.0),
            r: Vector1::new(0.7),
            delta: Vector1::new(1e-5),
            eta3: Vector1::new(0.0),
            gamma: Vector1::new(10.0),
            boundary_layer: Vector1::new(0.2),
        };
        let mut t = Tsmc::new(g, &spo, dt).unwrap();
        // ŝ = 0.1 rad/s from a velocity error alone (ê = 0, x̃1 = 0).
        let est = SpoEstimate {
            position: Vector1::new(0.0),
            velocity: Vector1::new(0.1),
            perturbation: Vector1::new(0.0),
            position_error: Vector1::new(0.0),
        };
        let r = Reference {
            position: Vector1::new(0.0),
            velocity: Vector1::new(0.0),
            acceleration: Vector1::new(0.0),
        };
        let k = t.switching_gain()[0];
        let switching = |t: &Tsmc<1>| {
            let singular = 10.0 * 0.7 * 1e-5f64.powf(-0.3) * 0.1;
            -t.control(&spo, &est, &r).ubar[0] * spo.alpha3[0] - singular
        };
        assert!((switching(&t) - k * 0.5).abs() < 1e-9 * k);
        t.set_boundary_layer(&Vector1::new(5.0));
        assert_eq!(t.boundary_layer()[0], 5.0);
        assert!((switching(&t) - k * 0.02).abs() < 1e-9 * k);
        for thin in [0.05, f64::NAN, -1.0] {
            t.set_boundary_layer(&Vector1::new(thin));
            assert_eq!(t.boundary_layer()[0], 0.2);
        }
    }
}
