//! Leader device (eq 36 of 000): a 3-DOF electric arm, gravity-balanced, with
//! the operator's hand on it.
//!
//! True dynamics per joint: `J θ̈ + B θ̇ + F_c tanh(θ̇/v_s) = sat(u) + τ_h`,
//! with `τ_h` from the [`Operator`] evaluated inside the integrator, so hand and
//! device are integrated as one system. The reflex share of the hand acts on
//! the device state of one reflex delay ago, kept in a ring of past states
//! allocated at construction.

use crate::encoder::EncoderParams;
use crate::integrate::rk4;
use crate::operator::Operator;
use nalgebra::{SVector, Vector3};
use rand::rngs::SmallRng;
use rand::SeedableRng;
use teleop_control::station::LeaderHardware;

/// True parameters of the leader device.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeaderDeviceParams {
    /// Joint inertia (kg·m²).
    pub inertia: [f64; 3],
    /// Viscous damping (N·m·s/rad).
    pub damping: [f64; 3],
    /// Coulomb friction (N·m).
    pub coulomb: [f64; 3],
    /// Motor torque limit (N·m).
    pub torque_limit: [f64; 3],
    /// Encoders.
    pub encoder: EncoderParams,
    /// RK4 sub-steps per control period.
    pub substeps: u32,
}

impl Default for LeaderDeviceParams {
    fn default() -> Self {
        Self {
            inertia: [0.030, 0.025, 0.012],
            damping: [0.08, 0.08, 0.05],
            coulomb: [0.05, 0.05, 0.03],
            torque_limit: [20.0, 20.0, 25.0],
            // 1 count RMS of a 16-bit encoder, as on the arm
            encoder: EncoderParams {
                counts_per_rev: 1 << 16,
                noise_std: 0.0055f64.to_radians(),
            },
            substeps: 1,
        }
    }
}

/// Simulated leader device with the operator's hand on it.
#[derive(Debug, Clone)]
pub struct LeaderDevice {
    params: LeaderDeviceParams,
    operator: Operator,
    /// `[θ (3), θ̇ (3)]`.
    state: SVector<f64, 6>,
    torque: Vector3<f64>,
    powered: bool,
    time: f64,
    script_time: f64,
    script_running: bool,
    script_rate: f64,
    /// Past `(time, θ, θ̇)`, newest at `history_head`, for the reflex delay.
    history: Vec<(f64, Vector3<f64>, Vector3<f64>)>,
    history_head: usize,
    rng: SmallRng,
}

impl LeaderDevice {
    /// A device at rest at `start` (rad), amplifiers off, stepped at
    /// `period` (s) or faster (it sizes the reflex-delay history).
    pub fn new(
        params: LeaderDeviceParams,
        operator: Operator,
        start: Vector3<f64>,
        period: f64,
        seed: u64,
    ) -> Self {
        let mut state = SVector::<f64, 6>::zeros();
        state.fixed_rows_mut::<3>(0).copy_from(&start);
        let len = (operator.reflex_delay / period.max(1e-6)).ceil() as usize + 2;
        Self {
            params,
            operator,
            state,
            torque: Vector3::zeros(),
            powered: false,
            time: 0.0,
            script_time: 0.0,
            script_running: true,
            script_rate: 1.0,
            history: vec![(0.0, start, Vector3::zeros()); len],
            history_head: 0,
            rng: SmallRng::seed_from_u64(seed),
        }
    }

    /// Switch the motor amplifiers; off means zero motor torque.
    pub fn set_amplifiers(&mut self, on: bool) {
        self.powered = on;
    }

    /// True joint angles (rad).
    pub fn position(&self) -> Vector3<f64> {
        self.state.fixed_rows::<3>(0).into()
    }

    /// True joint velocities (rad/s).
    pub fn velocity(&self) -> Vector3<f64> {
        self.state.fixed_rows::<3>(3).into()
    }

    /// Torque the hand applies now (N·m).
    pub fn hand_torque(&self) -> Vector3<f64> {
        self.operator.torque(
            self.script_time,
            self.current_rate(),
            &self.position(),
            &self.velocity(),
            &self.sensed(),
        )
    }

    /// The device state the operator's reflex responds to: the newest past
    /// state at least one reflex delay old (the oldest kept if none is).
    fn sensed(&self) -> (Vector3<f64>, Vector3<f64>) {
        // from the oldest forward: the ring holds just over one delay, so the
        // newest state old enough is one or two entries in
        let n = self.history.len();
        let due = self.time - self.operator.reflex_delay + 1e-12;
        let mut k = (self.history_head + 1) % n;
        for _ in 1..n {
            let next = (k + 1) % n;
            if self.history[next].0 > due {
                break;
            }
            k = next;
        }
        let (_, q, qd) = self.history[k];
        (q, qd)
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Where the operator is in the script (s of script time).
    pub fn script_time(&self) -> f64 {
        self.script_time
    }

    /// Run or pause the operator's script: while paused the hand holds the
    /// script's pose at the current script time. Running by default.
    pub fn run_script(&mut self, running: bool) {
        self.script_running = running;
    }

    /// Jump the operator's script to script time `t` (s).
    pub fn seek_script(&mut self, t: f64) {
        self.script_time = t;
    }

    /// Play the script `rate` times faster than real time (default 1).
    pub fn set_script_rate(&mut self, rate: f64) {
        self.script_rate = rate;
    }

    fn current_rate(&self) -> f64 {
        if self.script_running {
            self.script_rate
        } else {
            0.0
        }
    }

    /// Advance by `dt` (s) with the last written torque held.
    pub fn step(&mut self, dt: f64) {
        let n = self.params.substeps.max(1);
        let h = dt / n as f64;
        let p = self.params;
        let u = if self.powered {
            Vector3::from_fn(|j, _| self.torque[j].clamp(-p.torque_limit[j], p.torque_limit[j]))
        } else {
            Vector3::zeros()
        };
        let rate = self.current_rate();
        let sensed = self.sensed();
        for _ in 0..n {
            let t0 = self.script_time;
            let op = &self.operator;
            // RK4 asks for the hand's target at the sub-step's start, middle
            // (twice) and end: sample the script three times, not four.
            let targets = [0.0, 0.5, 1.0].map(|k| op.target(t0 + rate * h * k, rate));
            let f = |x: &SVector<f64, 6>, tau: f64| {
                let q: Vector3<f64> = x.fixed_rows::<3>(0).into();
                let qd: Vector3<f64> = x.fixed_rows::<3>(3).into();
                let k = ((2.0 * tau / h).round() as usize).min(2);
                let th = op.torque_to(&targets[k], &q, &qd, &sensed);
                let mut dx = SVector::<f64, 6>::zeros();
                for j in 0..3 {
                    dx[j] = qd[j];
                    dx[3 + j] =
                        (u[j] + th[j] - p.damping[j] * qd[j] - crate::coulomb(p.coulomb[j], qd[j]))
                            / p.inertia[j];
                }
                dx
            };
            // physical time τ from the sub-step's start; the hand's target at script time t0 + rate·τ
            self.state = rk4(&self.state, 0.0, h, f);
            self.time += h;
            self.script_time += h * rate;
        }
        self.history_head = (self.history_head + 1) % self.history.len();
        self.history[self.history_head] = (self.time, self.position(), self.velocity());
    }
}

impl LeaderHardware<3> for LeaderDevice {
    fn read(&mut self) -> Vector3<f64> {
        let q = self.position();
        Vector3::from_fn(|j, _| self.params.encoder.measure(q[j], &mut self.rng))
    }

    fn write(&mut self, torque: &Vector3<f64>) {
        self.torque = *torque;
    }
}
