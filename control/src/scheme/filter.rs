//! The first-order filters the schemes of 001 use: the low-pass filter on
//! outgoing waves (`1/(1 + s/ω_c)`, Table 4.4 of 001) and the filtered
//! derivative `s/(τ_c s + 1)` of eq 4.1 and §4.3 of 001.
//!
//! Both are discretised so that they stay stable for any period and so that
//! the properties the schemes rely on hold exactly in discrete time, not only
//! in the limit `dt → 0`:
//!
//! * [`LowPass`] is the zero-order-hold discretisation
//!   `y_k = y_{k−1} + a (x_k − y_{k−1})`, `a = 1 − e^{−ω_c dt}`. Its gain is at
//!   most 1 at every frequency, so from rest `Σ y² ≤ Σ x²` over every prefix:
//!   a filtered wave never carries more energy than the wave it filters.
//! * [`FilteredDerivative`] is the backward-Euler discretisation
//!   `(τ_c + dt) y_k = τ_c y_{k−1} + x_k − x_{k−1}`. Summed, it telescopes:
//!   `dt Σ y = x_k − x_0 − τ_c y_k`, so integrating the filtered velocity gives
//!   back the displacement with no drift (a zero-order-hold version has a gain
//!   error of about `dt/(2τ_c)`, 25 % at 1 kHz with 001's `τ_c = 2 ms`).

use crate::JointVector;

/// `1/(1 + s/ω_c)` per joint, zero-order hold (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass<const N: usize> {
    /// Cut-off frequency `ω_c` per joint (rad/s); `∞` passes the input through.
    cutoff: JointVector<N>,
    state: JointVector<N>,
}

impl<const N: usize> LowPass<N> {
    /// A filter at rest (output zero) with cut-off `cutoff` (rad/s) per joint.
    pub fn new(cutoff: JointVector<N>) -> Self {
        Self {
            cutoff,
            state: JointVector::zeros(),
        }
    }

    /// Back to rest.
    pub fn reset(&mut self) {
        self.state = JointVector::zeros();
    }

    /// Filter one sample `x` taken `dt` (s) after the previous one.
    pub fn step(&mut self, x: &JointVector<N>, dt: f64) -> JointVector<N> {
        for j in 0..N {
            let a = if self.cutoff[j].is_infinite() {
                1.0
            } else {
                -(-self.cutoff[j] * dt).exp_m1()
            };
            self.state[j] += a * (x[j] - self.state[j]);
        }
        self.state
    }

    /// The last output.
    pub fn output(&self) -> JointVector<N> {
        self.state
    }
}

/// `s/(τ_c s + 1)` per joint, backward Euler (see the module documentation):
/// the velocity estimate of 001 §4.3 and of eq 4.1's derivative term.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilteredDerivative<const N: usize> {
    /// Time constant `τ_c` per joint (s); 0 is the plain backward difference.
    tau: JointVector<N>,
    last_input: Option<JointVector<N>>,
    output: JointVector<N>,
}

impl<const N: usize> FilteredDerivative<N> {
    /// A differentiator with time constant `tau` (s) per joint; the first
    /// sample only sets the reference (output zero).
    pub fn new(tau: JointVector<N>) -> Self {
        Self {
            tau,
            last_input: None,
            output: JointVector::zeros(),
        }
    }

    /// Forget the history (the next sample sets the reference again).
    pub fn reset(&mut self) {
        self.last_input = None;
        self.output = JointVector::zeros();
    }

    /// Differentiate sample `x` taken `dt` (s) after the previous one.
    pub fn step(&mut self, x: &JointVector<N>, dt: f64) -> JointVector<N> {
        if let Some(last) = self.last_input {
            for j in 0..N {
                let t = self.tau[j];
                self.output[j] = (t * self.output[j] + x[j] - last[j]) / (t + dt);
            }
        }
        self.last_input = Some(*x);
        self.output
    }

    /// The last output.
    pub fn output(&self) -> JointVector<N> {
        self.output
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;
    use proptest::prelude::*;

    #[test]
    fn low_pass_settles_to_its_input_with_the_time_constant() {
        let mut f = LowPass::new(Vector1::new(20.0));
        let dt = 1e-3;
        let mut y = 0.0;
        for _ in 0..50 {
            y = f.step(&Vector1::new(1.0), dt)[0];
        }
        // After one time constant (50 ms = 1/20 s): 1 − e^{−1}.
        assert!((y - (1.0 - (-1.0f64).exp())).abs() < 1e-12, "{y}");
    }

    #[test]
    fn derivative_of_a_ramp_converges_to_its_slope() {
        let mut d = FilteredDerivative::new(Vector1::new(0.002));
        let dt = 1e-3;
        let mut v = 0.0;
        for k in 0..100 {
            v = d.step(&Vector1::new(3.0 * k as f64 * dt), dt)[0];
        }
        assert!((v - 3.0).abs() < 1e-9, "{v}");
    }

    proptest! {
        /// From rest, a filtered signal never has more energy than its input.
        #[test]
        fn low_pass_never_adds_energy(
            xs in proptest::collection::vec(-10.0f64..10.0, 1..400),
            cutoff in 0.1f64..1000.0,
        ) {
            let mut f = LowPass::new(Vector1::new(cutoff));
            let (mut ein, mut eout) = (0.0, 0.0);
            for x in xs {
                let y = f.step(&Vector1::new(x), 1e-3)[0];
                ein += x * x;
                eout += y * y;
                prop_assert!(eout <= ein * (1.0 + 1e-12) + 1e-12);
            }
        }

        /// Integrating the filtered velocity gives back the displacement, up to
        /// the filter's lag term `τ_c y_k` (no drift).
        #[test]
        fn integrated_derivative_does_not_drift(
            xs in proptest::collection::vec(-1.0f64..1.0, 2..400),
            tau in 0.0f64..0.05,
        ) {
            let dt = 1e-3;
            let mut d = FilteredDerivative::new(Vector1::new(tau));
            let mut sum = 0.0;
            for x in &xs {
                sum += d.step(&Vector1::new(*x), dt)[0] * dt;
            }
            let expected = xs[xs.len() - 1] - xs[0] - tau * d.output()[0];
            prop_assert!((sum - expected).abs() < 1e-9);
        }
    }
}
