//! A force/torque sensor at the follower's tool, its reading mapped to joint
//! torques (the KFB scheme of 001 §4.2 reflects it to the leader): a
//! first-order low-pass of bandwidth `bandwidth_hz` on the true contact
//! torque, plus a constant bias and white Gaussian noise per joint.
//! Deterministic for a seed; allocation-free.
//!
//! `N` is the number of channels: 3 joint torques for the 3-DOF arm (the
//! default), 6 for the six-axis wrist sensor of 001's CRS A465, whose
//! channels are the wrench `[f; m]` at the tool (N, N·m).

use nalgebra::SVector;
use rand::rngs::SmallRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// Sensor parameters (joint space, N·m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceSensorParams<const N: usize = 3> {
    /// Constant offset per channel (N·m, or N).
    pub bias: SVector<f64, N>,
    /// Noise standard deviation per channel (N·m, or N).
    pub noise_std: SVector<f64, N>,
    /// First-order bandwidth (Hz), > 0.
    pub bandwidth_hz: f64,
}

/// The sensor's state.
#[derive(Debug, Clone)]
pub struct ForceSensor<const N: usize = 3> {
    params: ForceSensorParams<N>,
    filtered: SVector<f64, N>,
    rng: SmallRng,
}

impl<const N: usize> ForceSensor<N> {
    /// A sensor at rest (reading its bias), seeded.
    pub fn new(params: ForceSensorParams<N>, seed: u64) -> Self {
        Self {
            params,
            filtered: SVector::zeros(),
            rng: SmallRng::seed_from_u64(seed),
        }
    }

    /// Sample the true contact torque `truth` (N·m) held for `dt` (s) and
    /// return the reading (N·m). The filter is the exact zero-order-hold
    /// discretisation of `1/(1 + s/ω)`, `ω = 2π·bandwidth_hz`.
    pub fn read(&mut self, truth: &SVector<f64, N>, dt: f64) -> SVector<f64, N> {
        let p = self.params;
        let a = -(-2.0 * std::f64::consts::PI * p.bandwidth_hz * dt).exp_m1();
        self.filtered += (truth - self.filtered) * a;
        let mut out = self.filtered + p.bias;
        for j in 0..N {
            if p.noise_std[j] > 0.0 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                out[j] += p.noise_std[j] * n;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn settles_on_the_truth_plus_bias_with_the_stated_bandwidth() {
        let params = ForceSensorParams {
            bias: Vector3::new(1.0, -2.0, 0.0),
            noise_std: Vector3::zeros(),
            bandwidth_hz: 50.0,
        };
        let mut s = ForceSensor::new(params, 1);
        let truth = Vector3::new(10.0, 10.0, 10.0);
        let dt = 1e-4;
        // One time constant (1/(2π·50) s ≈ 3.18 ms): 63 % of the step.
        let tau = 1.0 / (2.0 * std::f64::consts::PI * 50.0);
        let n = (tau / dt).round() as usize;
        let mut r = Vector3::zeros();
        for _ in 0..n {
            r = s.read(&truth, dt);
        }
        assert!((r[2] - 10.0 * (1.0 - (-1.0f64).exp())).abs() < 0.05, "{r}");
        for _ in 0..2000 {
            r = s.read(&truth, dt);
        }
        assert!((r - Vector3::new(11.0, 8.0, 10.0)).abs().max() < 1e-9);
    }

    #[test]
    fn noise_has_the_stated_spread() {
        let params = ForceSensorParams {
            bias: Vector3::zeros(),
            noise_std: Vector3::new(0.0, 2.0, 0.0),
            bandwidth_hz: 100.0,
        };
        let mut s = ForceSensor::new(params, 7);
        let n = 20_000;
        let samples: Vec<f64> = (0..n).map(|_| s.read(&Vector3::zeros(), 1e-3)[1]).collect();
        let mean = samples.iter().sum::<f64>() / n as f64;
        let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(
            mean.abs() < 0.1 && (var.sqrt() - 2.0).abs() < 0.1,
            "{mean} {var}"
        );
        assert_eq!(s.read(&Vector3::zeros(), 1e-3)[0], 0.0);
    }
}
