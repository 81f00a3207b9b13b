//! Model-mediated teleoperation (beyond 001): the follower fits a local model
//! of what it touches and sends the model instead of forces; the leader
//! renders that model at its own rate, so the force the operator feels is not
//! inside a delayed loop (Mitra & Niemeyer 2008; Passenberg, Peer & Buss 2010).
//!
//! The model, per joint, is a one-sided spring `τ_e = k (q − q₀)` active on
//! one side of the surface position `q₀` (joint space here; Cartesian for the
//! 6-DOF robots, with the same code on task coordinates).
//!
//! * [`ContactEstimator`] (follower): contact starts when `|τ_e|` rises past
//!   `threshold` and ends when it falls below half of it. In contact,
//!   recursive least squares with forgetting factor `λ` fits `τ_e = θ₁ q + θ₂`
//!   (`k = θ₁`, `q₀ = −θ₂/θ₁`); the stiffness sent is clamped to
//!   `[0, max_stiffness]` and only sent once the fit has `min_samples` samples.
//!   `τ_e` is the SPO's sensorless estimate (000 eqs 45-48) or a sensor.
//! * [`render`] (leader): `τ_m = −k (q_m − q₀)` when the leader is past the
//!   surface on the side the contact was made from, zero otherwise.
//!
//! A model whose stiffness changes while the leader is inside the surface
//! can add energy; the estimator therefore starts each contact's stiffness
//! from zero and limits how fast it may change (`max_stiffness_rate`), and `max_stiffness` keeps the rendered
//! spring inside what the leader device renders passively at its rate.

use crate::JointVector;

/// The contact model of one joint, as sent to the leader.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointContact {
    /// In contact (the model is to be rendered).
    pub active: bool,
    /// Stiffness `k` (N·m/rad, ≥ 0).
    pub stiffness: f64,
    /// Surface position `q₀` (rad).
    pub surface: f64,
    /// Side the contact is on: +1 if the surface is met moving in +q, −1 otherwise.
    pub side: f64,
}

/// Estimator settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorSettings {
    /// Reaction torque that starts a contact (N·m).
    pub threshold: f64,
    /// RLS forgetting factor `λ` in (0, 1].
    pub forgetting: f64,
    /// Largest stiffness sent (N·m/rad).
    pub max_stiffness: f64,
    /// Largest change of the sent stiffness (N·m/rad per s).
    pub max_stiffness_rate: f64,
    /// Samples in contact before a model is sent.
    pub min_samples: u32,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Rls {
    theta: [f64; 2],
    p: [[f64; 2]; 2],
    samples: u32,
}

impl Rls {
    fn new() -> Self {
        Self {
            theta: [0.0; 2],
            p: [[1e6, 0.0], [0.0, 1e6]],
            samples: 0,
        }
    }

    /// One RLS update with regressor `[q, 1]` and measurement `y`.
    fn update(&mut self, q: f64, y: f64, lambda: f64) {
        let phi = [q, 1.0];
        let p = self.p;
        let pphi = [p[0][0] * phi[0] + p[0][1], p[1][0] * phi[0] + p[1][1]];
        let denom = lambda + phi[0] * pphi[0] + pphi[1];
        let gain = [pphi[0] / denom, pphi[1] / denom];
        let err = y - (self.theta[0] * phi[0] + self.theta[1]);
        self.theta[0] += gain[0] * err;
        self.theta[1] += gain[1] * err;
        for (i, row) in self.p.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (p[i][j] - gain[i] * pphi[j]) / lambda;
            }
        }
        self.samples = self.samples.saturating_add(1);
    }
}

/// The follower's on-line contact model fit (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactEstimator<const N: usize> {
    settings: EstimatorSettings,
    rls: [Rls; N],
    model: [JointContact; N],
}

impl<const N: usize> ContactEstimator<N> {
    /// No contact yet.
    pub fn new(settings: EstimatorSettings) -> Self {
        Self {
            settings,
            rls: [Rls::new(); N],
            model: [JointContact::default(); N],
        }
    }

    /// Forget every contact.
    pub fn reset(&mut self) {
        *self = Self::new(self.settings);
    }

    /// One tick with the follower's position `q` (rad) and reaction torque
    /// `τ_e` (N·m); returns the model to send.
    pub fn step(
        &mut self,
        q: &JointVector<N>,
        tau_e: &JointVector<N>,
        dt: f64,
    ) -> [JointContact; N] {
        let s = self.settings;
        for j in 0..N {
            let (qj, t) = (q[j], tau_e[j]);
            if !(qj.is_finite() && t.is_finite()) {
                self.model[j] = JointContact::default();
                self.rls[j] = Rls::new();
                continue;
            }
            let m = &mut self.model[j];
            let in_contact = if m.active || self.rls[j].samples > 0 {
                t.abs() > 0.5 * s.threshold
            } else {
                t.abs() > s.threshold
            };
            if !in_contact {
                *m = JointContact::default();
                self.rls[j] = Rls::new();
                continue;
            }
            let rls = &mut self.rls[j];
            if rls.samples == 0 {
                m.side = t.signum();
            }
            rls.update(qj, t, s.forgetting);
            let [k, c] = rls.theta;
            if rls.samples >= s.min_samples && k > 0.0 {
                let target = k.min(s.max_stiffness);
                // From zero at the start of a contact, then rate-limited.
                let step = s.max_stiffness_rate * dt;
                m.stiffness += (target - m.stiffness).clamp(-step, step);
                m.surface = -c / k;
                m.active = true;
            }
        }
        self.model
    }
}

/// The leader's rendering of the received model: `τ_m = −k (q_m − q₀)` past
/// the surface on the contact's side, zero elsewhere and for inactive joints.
/// `k` is at most `max_stiffness` (N·m/rad), this side's own cap of the
/// estimator's: a received stiffness above it (a peer's bug, or another
/// configuration) is rendered at the cap, never stiffer.
pub fn render<const N: usize>(
    model: &[JointContact; N],
    q_m: &JointVector<N>,
    max_stiffness: f64,
) -> JointVector<N> {
    JointVector::from_fn(|j, _| {
        let m = model[j];
        let penetration = (q_m[j] - m.surface) * m.side;
        if m.active && penetration > 0.0 && m.stiffness.is_finite() {
            -m.stiffness.min(max_stiffness) * (q_m[j] - m.surface)
        } else {
            0.0
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;

    const SETTINGS: EstimatorSettings = EstimatorSettings {
        threshold: 1.0,
        forgetting: 0.999,
        max_stiffness: 1e4,
        max_stiffness_rate: 1e9,
        min_samples: 20,
    };

    #[test]
    fn the_fit_recovers_a_wall_and_the_leader_renders_it() {
        // A wall at 0.3 rad with 2000 N·m/rad, pressed slowly past 0.3.
        let mut e = ContactEstimator::<1>::new(SETTINGS);
        let mut model = [JointContact::default()];
        for k in 0..500 {
            let q = 0.3 + 0.0005 * k as f64;
            let tau = 2000.0 * (q - 0.3);
            model = e.step(&Vector1::new(q), &Vector1::new(tau), 1e-3);
        }
        let m = model[0];
        assert!(m.active && m.side == 1.0);
        assert!((m.stiffness - 2000.0).abs() < 1.0, "{m:?}");
        assert!((m.surface - 0.3).abs() < 1e-4, "{m:?}");
        // The leader inside the wall is pushed out; outside it feels nothing.
        assert!((render(&model, &Vector1::new(0.31), 1e4)[0] + 2000.0 * 0.01).abs() < 0.1);
        assert_eq!(render(&model, &Vector1::new(0.29), 1e4)[0], 0.0);
        // A stiffness above this side's cap is rendered at the cap.
        let mut stiff = model;
        stiff[0].stiffness = 1e12;
        assert!((render(&stiff, &Vector1::new(0.31), 1e3)[0] + 1e3 * 0.01).abs() < 0.1);
    }

    #[test]
    fn leaving_the_contact_clears_the_model() {
        let mut e = ContactEstimator::<1>::new(SETTINGS);
        for k in 0..100 {
            let q = 0.1 + 0.001 * k as f64;
            e.step(&Vector1::new(q), &Vector1::new(-500.0 * (q - 0.05)), 1e-3);
        }
        let m = e.step(&Vector1::new(0.0), &Vector1::new(0.2), 1e-3)[0];
        assert!(!m.active && m.stiffness == 0.0);
    }

    #[test]
    fn the_sent_stiffness_is_clamped_and_rate_limited() {
        let mut e = ContactEstimator::<1>::new(EstimatorSettings {
            max_stiffness: 1500.0,
            max_stiffness_rate: 1000.0,
            ..SETTINGS
        });
        let mut stiffness = Vec::new();
        for k in 0..2000 {
            let q = 0.3 + 0.0001 * k as f64;
            stiffness.push(
                e.step(
                    &Vector1::new(q),
                    &Vector1::new(5000.0 * (q - 0.3) + 2.0),
                    1e-3,
                )[0]
                .stiffness,
            );
        }
        assert!(stiffness.iter().all(|&k| k <= 1500.0));
        assert!(stiffness
            .windows(2)
            .all(|w| (w[1] - w[0]).abs() <= 1.0 + 1e-9));
        assert_eq!(*stiffness.last().unwrap(), 1500.0);
    }

    #[test]
    fn a_non_finite_input_drops_the_model() {
        let mut e = ContactEstimator::<1>::new(SETTINGS);
        for k in 0..100 {
            e.step(
                &Vector1::new(0.3 + 0.001 * k as f64),
                &Vector1::new(2.0 + k as f64),
                1e-3,
            );
        }
        assert!(!e.step(&Vector1::new(f64::NAN), &Vector1::new(3.0), 1e-3)[0].active);
    }
}
