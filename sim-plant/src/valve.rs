//! Servo-valve non-idealities between the driver's spool command and the
//! orifice opening: torque-motor hysteresis, null bias, second-order spool
//! dynamics with end stops, spool overlap (deadband) and flow saturation.
//!
//! Signal path per valve (all normalised to full spool stroke):
//! `u → play(u; h) → + b → spool ẍ = ω²(u_h + b − x) − 2ζω ẋ, |x| ≤ 1 →
//!  opening a(x) = sign(x)·max(|x| − d, 0)/(1 − d) → Q = sat(K_v a √Δp, Q_max)`.
//! With `natural_frequency_hz = 0` the spool is first order with the
//! cylinder's `valve_time_constant` instead.

/// Non-ideal behaviour of one four-way servo valve.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ValveParams {
    /// Spool natural frequency (Hz); 0 = first-order spool with the
    /// cylinder's `valve_time_constant`. 0 ..= 1000.
    pub natural_frequency_hz: f64,
    /// Spool damping ratio, 0.1 ..= 2.
    pub damping_ratio: f64,
    /// Spool overlap each side of centre, as a fraction of full stroke: no
    /// flow while `|x| ≤ deadband`. 0 ..= 0.3.
    pub deadband: f64,
    /// Spool offset at zero command (fraction of stroke), −0.1 ..= 0.1.
    pub null_bias: f64,
    /// Full width of the torque motor's hysteresis band (fraction of full
    /// command): the spool target follows the command through a play
    /// (backlash) of this width. 0 ..= 0.2.
    pub hysteresis: f64,
    /// Largest flow through one land, as a multiple of the rated flow
    /// (flow forces and internal passages limit it), 0.5 ..= 5.
    pub flow_limit: f64,
}

impl ValveParams {
    /// An ideal valve: no deadband, bias or hysteresis, no flow limit,
    /// first-order spool.
    pub const IDEAL: Self = Self {
        natural_frequency_hz: 0.0,
        damping_ratio: 0.7,
        deadband: 0.0,
        null_bias: 0.0,
        hysteresis: 0.0,
        flow_limit: 5.0,
    };

    /// Orifice opening (fraction of full) for spool position `x`: zero inside
    /// the overlap, then linear so that full stroke is full opening.
    #[inline]
    pub fn opening(&self, x: f64) -> f64 {
        let x = x.clamp(-1.0, 1.0);
        let open = (x.abs() - self.deadband).max(0.0) / (1.0 - self.deadband);
        open.copysign(x)
    }

    /// Play operator of width [`hysteresis`](Self::hysteresis): the new
    /// output for command `u` given the previous output `prev`.
    #[inline]
    pub fn play(&self, prev: f64, u: f64) -> f64 {
        let half = 0.5 * self.hysteresis;
        prev.clamp(u - half, u + half)
    }

    /// Spool acceleration (1/s²; first order: velocity, 1/s) towards the
    /// target `target` from position `x` and velocity `v`, with the
    /// first-order time constant `tau` (s) used when the natural frequency is 0.
    #[inline]
    pub fn spool_rate(&self, target: f64, x: f64, v: f64, tau: f64) -> (f64, f64) {
        if self.natural_frequency_hz > 0.0 {
            let w = std::f64::consts::TAU * self.natural_frequency_hz;
            (v, w * w * (target - x) - 2.0 * self.damping_ratio * w * v)
        } else {
            ((target - x) / tau, 0.0)
        }
    }
}

impl Default for ValveParams {
    /// A proportional servo valve of the class a dismantling arm carries:
    /// 50 Hz, ζ = 0.7 spool (90° phase at 50 Hz; slower in phase than the
    /// 4 ms first-order spool it replaces), 2 % overlap, 1 % null bias, 1 %
    /// hysteresis, flow saturating at 1.5 × rated.
    fn default() -> Self {
        Self {
            natural_frequency_hz: 50.0,
            damping_ratio: 0.7,
            deadband: 0.02,
            null_bias: 0.01,
            hysteresis: 0.01,
            flow_limit: 1.5,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadband_gives_no_opening_below_threshold_and_full_at_full_stroke() {
        let v = ValveParams::default();
        assert_eq!(v.opening(0.019), 0.0);
        assert_eq!(v.opening(-0.019), 0.0);
        assert!(v.opening(0.03) > 0.0 && v.opening(-0.03) < 0.0);
        assert!((v.opening(1.0) - 1.0).abs() < 1e-12);
        assert!((v.opening(-2.0) + 1.0).abs() < 1e-12);
    }

    #[test]
    fn hysteresis_ignores_a_reversal_smaller_than_its_width() {
        let v = ValveParams {
            hysteresis: 0.02,
            ..ValveParams::IDEAL
        };
        let up = v.play(0.0, 0.1);
        assert!((up - 0.09).abs() < 1e-12);
        // back by less than the width: output stays
        assert_eq!(v.play(up, 0.085), up);
        // further: it follows at the other edge
        assert!((v.play(up, 0.05) - 0.06).abs() < 1e-12);
    }
}
