//! Incremental/absolute encoder model: quantisation and optional noise.

use rand::rngs::SmallRng;
use rand_distr::{Distribution, Normal};

/// Encoder parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderParams {
    /// Counts per revolution (after quadrature); 0 disables quantisation.
    pub counts_per_rev: u32,
    /// Standard deviation of additive noise (rad; `noise_std_deg` in files),
    /// applied before quantisation.
    #[serde(rename = "noise_std_deg", with = "teleop_control::units::degrees")]
    pub noise_std: f64,
}

impl EncoderParams {
    /// Resolution (rad per count), or 0 without quantisation.
    pub fn resolution(&self) -> f64 {
        if self.counts_per_rev == 0 {
            0.0
        } else {
            std::f64::consts::TAU / self.counts_per_rev as f64
        }
    }

    /// What the encoder reports for the true angle `theta` (rad).
    pub fn measure(&self, theta: f64, rng: &mut SmallRng) -> f64 {
        let noisy = if self.noise_std > 0.0 {
            let n = Normal::new(0.0, self.noise_std).map_or(0.0, |d| d.sample(rng));
            theta + n
        } else {
            theta
        };
        let res = self.resolution();
        if res > 0.0 {
            (noisy / res).round() * res
        } else {
            noisy
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn quantises_to_counts() {
        let e = EncoderParams {
            counts_per_rev: 4096,
            noise_std: 0.0,
        };
        let mut rng = SmallRng::seed_from_u64(1);
        let res = e.resolution();
        let m = e.measure(0.123_456, &mut rng);
        assert!(((m / res) - (m / res).round()).abs() < 1e-9);
        assert!((m - 0.123_456).abs() <= res / 2.0 + 1e-12);
    }
}
