//! `[cartesian.sensor]`: the simulated wrist sensor of the 6-DOF KFB scheme.

use serde::{Deserialize, Serialize};

/// `[cartesian.sensor]`: the wrist force/torque sensor of 001's KFB on the
/// CRS A465 (simulated: a first-order low-pass of the true contact wrench,
/// plus a constant bias and white noise per channel), channels
/// `[f_x, f_y, f_z, m_x, m_y, m_z]` (N, N·m) in the base frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WristSensorConfig {
    /// Constant offset per channel (N, N·m), −100 ..= 100.
    pub bias: [f64; 6],
    /// White noise standard deviation per channel (N, N·m), 0 ..= 100.
    pub noise_std: [f64; 6],
    /// First-order bandwidth (Hz), 0.1 ..= 1e4.
    pub bandwidth_hz: f64,
}

impl Default for WristSensorConfig {
    /// A small strain-gauge wrist sensor (of the class of an ATI Mini40 as
    /// used on arms of the A465's size): 0.05 N / 0.002 N·m of residual
    /// offset after taring, 0.1 N / 0.005 N·m of noise, 100 Hz of output
    /// filter; the values of `sim-plant/tests/cartesian_schemes.rs`.
    fn default() -> Self {
        Self {
            bias: [0.05, -0.05, 0.05, 0.002, -0.002, 0.002],
            noise_std: [0.1, 0.1, 0.1, 0.005, 0.005, 0.005],
            bandwidth_hz: 100.0,
        }
    }
}
