//! Chamber-pressure transducers: first-order lag (sensing element and
//! anti-alias filter), additive noise, and an ADC of limited resolution over
//! the transducer's range, sampled when the control loop reads it.

use rand::rngs::SmallRng;
use rand_distr::{Distribution, StandardNormal};

/// One pressure transducer with its ADC channel.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct PressureSensorParams {
    /// Full-scale range (Pa); the ADC covers `0 ..= range`, readings clip there.
    pub range: f64,
    /// ADC resolution (bits); 0 disables quantisation. 0 ..= 24.
    pub bits: u32,
    /// Standard deviation of additive noise (Pa), 0 ..= 1e7.
    pub noise_std: f64,
    /// First-order lag of sensing element plus anti-alias filter (s); 0 = none.
    pub time_constant: f64,
}

impl Default for PressureSensorParams {
    /// A 250 bar (25 MPa) industrial transducer on a 12-bit ADC (6.1 kPa per
    /// count), 10 kPa RMS noise (0.04 % of full scale, the order of such a
    /// transducer's non-repeatability and the ADC's input noise), 1 ms lag
    /// (a 0.5 ms element behind a 160 Hz anti-alias filter).
    fn default() -> Self {
        Self {
            range: 25.0e6,
            bits: 12,
            noise_std: 1.0e4,
            time_constant: 1.0e-3,
        }
    }
}

impl PressureSensorParams {
    /// Pressure per ADC count (Pa), or 0 without quantisation.
    pub fn resolution(&self) -> f64 {
        if self.bits == 0 {
            0.0
        } else {
            self.range / ((1u64 << self.bits) - 1) as f64
        }
    }

    /// Advance the lagged reading `filtered` towards the true pressure `p`
    /// over `h` (s), exactly for `p` held over the step.
    #[inline]
    pub fn lag(&self, filtered: f64, p: f64, h: f64) -> f64 {
        if self.time_constant > 0.0 {
            filtered + (p - filtered) * (1.0 - (-h / self.time_constant).exp())
        } else {
            p
        }
    }

    /// What the ADC reports for the lagged pressure `filtered` (Pa).
    pub fn sample(&self, filtered: f64, rng: &mut SmallRng) -> f64 {
        let noise = if self.noise_std > 0.0 {
            let n: f64 = StandardNormal.sample(rng);
            n * self.noise_std
        } else {
            0.0
        };
        let v = (filtered + noise).clamp(0.0, self.range);
        let res = self.resolution();
        if res > 0.0 {
            (v / res).round() * res
        } else {
            v
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn quantised_clipped_and_lagged() {
        let s = PressureSensorParams {
            noise_std: 0.0,
            ..Default::default()
        };
        let mut rng = SmallRng::seed_from_u64(1);
        let res = s.resolution();
        assert!((res - 25.0e6 / 4095.0).abs() < 1e-9);
        let m = s.sample(5.0e6 + 1000.0, &mut rng);
        assert!(((m / res) - (m / res).round()).abs() < 1e-9 && (m - 5.001e6).abs() <= res / 2.0);
        assert_eq!(s.sample(-1.0e5, &mut rng), 0.0);
        // after one time constant the lag has covered 63 % of a step
        let mut f = 0.0;
        for _ in 0..10 {
            f = s.lag(f, 1.0e6, 1.0e-4);
        }
        assert!((f / 1.0e6 - (1.0 - (-1.0f64).exp())).abs() < 1e-9);
    }
}
