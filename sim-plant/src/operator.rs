//! The operator: a hand of given stiffness and damping that pulls the leader
//! along a scripted target trajectory and yields to the torque the leader
//! reflects. "The operator feels the reaction force" is then the change of the
//! hand torque `τ_h`.

use nalgebra::Vector3;

/// A per-joint scripted trajectory: waypoints `(t [s], angle [rad])` joined by
/// minimum-jerk segments (zero velocity and acceleration at each waypoint),
/// held constant before the first and after the last.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    /// Waypoints per joint, sorted by time.
    pub joints: [Vec<(f64, f64)>; 3],
}

impl Trajectory {
    /// Target angle and velocity `(rad, rad/s)` of every joint at time `t` (s).
    pub fn sample(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let mut q = Vector3::zeros();
        let mut qd = Vector3::zeros();
        for (j, w) in self.joints.iter().enumerate() {
            let (a, b) = sample_joint(w, t);
            q[j] = a;
            qd[j] = b;
        }
        (q, qd)
    }

    /// Time of the last waypoint (s).
    pub fn end_time(&self) -> f64 {
        self.joints
            .iter()
            .filter_map(|w| w.last().map(|p| p.0))
            .fold(0.0, f64::max)
    }
}

fn sample_joint(w: &[(f64, f64)], t: f64) -> (f64, f64) {
    let Some(first) = w.first() else {
        return (0.0, 0.0);
    };
    if t <= first.0 {
        return (first.1, 0.0);
    }
    for seg in w.windows(2) {
        let ((t0, q0), (t1, q1)) = (seg[0], seg[1]);
        if t < t1 {
            let d = t1 - t0;
            let s = (t - t0) / d;
            let p = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
            let dp = 30.0 * s * s * (1.0 - s) * (1.0 - s) / d;
            return (q0 + (q1 - q0) * p, (q1 - q0) * dp);
        }
    }
    (w[w.len() - 1].1, 0.0)
}

/// The operator's hand.
///
/// `τ_h = (1 − ρ)[K_h (θ_t − θ) + B_h (θ̇_t − θ̇)] + ρ[K_h (θ_t − θ_d) + B_h (θ̇_t − θ̇_d)]`:
/// the intrinsic (muscle) share `1 − ρ` acts on the device state now, the
/// reflex share `ρ` on the state `θ_d, θ̇_d` the operator sensed a reflex
/// delay ago. The target `θ_t` carries an optional physiological tremor.
#[derive(Debug, Clone, PartialEq)]
pub struct Operator {
    /// Hand stiffness per joint (N·m/rad).
    pub stiffness: Vector3<f64>,
    /// Hand damping per joint (N·m·s/rad).
    pub damping: Vector3<f64>,
    /// Where the operator wants the leader to be.
    pub trajectory: Trajectory,
    /// Delay of the reflex share (s).
    pub reflex_delay: f64,
    /// Share `ρ` of stiffness and damping that is reflex, 0 ..= 1.
    pub reflex_share: f64,
    /// Tremor amplitude per joint on the target (rad); zero for none.
    pub tremor: Vector3<f64>,
    /// Tremor frequency (Hz).
    pub tremor_hz: f64,
}

impl Operator {
    /// A hand without reflex delay or tremor.
    pub fn new(stiffness: Vector3<f64>, damping: Vector3<f64>, trajectory: Trajectory) -> Self {
        Self {
            stiffness,
            damping,
            trajectory,
            reflex_delay: 0.0,
            reflex_share: 0.0,
            tremor: Vector3::zeros(),
            tremor_hz: 9.0,
        }
    }

    /// Target angle and velocity at script time `t` (s) played `rate` times
    /// faster than real time, tremor included (the tremor runs in real time
    /// `t / rate`; a paused script, rate 0, has none).
    pub fn target(&self, t: f64, rate: f64) -> (Vector3<f64>, Vector3<f64>) {
        let (mut qt, qdt) = self.trajectory.sample(t);
        let mut qdt = qdt * rate;
        if rate > 0.0 && self.tremor != Vector3::zeros() {
            let w = std::f64::consts::TAU * self.tremor_hz;
            for j in 0..3 {
                // a fixed phase per joint, so the joints do not tremble in step
                let (s, c) = (w * t / rate + 2.1 * j as f64).sin_cos();
                qt[j] += self.tremor[j] * s;
                qdt[j] += self.tremor[j] * w * c;
            }
        }
        (qt, qdt)
    }

    /// Hand torque on the leader (N·m) at script time `t` (s) for leader state
    /// `q, qd` now and `sensed = (θ_d, θ̇_d)` one reflex delay ago, with the
    /// script played `rate` times faster than real time.
    pub fn torque(
        &self,
        t: f64,
        rate: f64,
        q: &Vector3<f64>,
        qd: &Vector3<f64>,
        sensed: &(Vector3<f64>, Vector3<f64>),
    ) -> Vector3<f64> {
        self.torque_to(&self.target(t, rate), q, qd, sensed)
    }

    /// [`torque`](Self::torque) towards a target `(θ_t, θ̇_t)` already sampled.
    #[inline]
    pub fn torque_to(
        &self,
        target: &(Vector3<f64>, Vector3<f64>),
        q: &Vector3<f64>,
        qd: &Vector3<f64>,
        sensed: &(Vector3<f64>, Vector3<f64>),
    ) -> Vector3<f64> {
        let (qt, qdt) = *target;
        let rho = self.reflex_share;
        let now = self.stiffness.component_mul(&(qt - q)) + self.damping.component_mul(&(qdt - qd));
        if rho == 0.0 {
            return now;
        }
        let late = self.stiffness.component_mul(&(qt - sensed.0))
            + self.damping.component_mul(&(qdt - sensed.1));
        now * (1.0 - rho) + late * rho
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimum_jerk_hits_waypoints_smoothly() {
        let tr = Trajectory {
            joints: [vec![], vec![(1.0, 0.0), (3.0, 1.0)], vec![(0.0, 0.5)]],
        };
        let (q, qd) = tr.sample(0.0);
        assert_eq!((q[1], qd[1], q[2]), (0.0, 0.0, 0.5));
        let (q, qd) = tr.sample(2.0);
        assert!((q[1] - 0.5).abs() < 1e-12 && (qd[1] - 15.0 / 16.0 * 2.0 / 2.0 * 0.8).abs() < 1.0);
        let (q, qd) = tr.sample(3.0);
        assert_eq!((q[1], qd[1]), (1.0, 0.0));
        // velocity is the derivative of position
        let h = 1e-6;
        let num = (tr.sample(1.7 + h).0[1] - tr.sample(1.7 - h).0[1]) / (2.0 * h);
        assert!((num - tr.sample(1.7).1[1]).abs() < 1e-6);
        assert_eq!(tr.end_time(), 3.0);
    }

    #[test]
    fn reflex_share_acts_on_the_sensed_state_and_tremor_moves_the_target() {
        let tr = Trajectory {
            joints: [vec![(0.0, 0.0)], vec![(0.0, 0.0)], vec![(0.0, 0.0)]],
        };
        let mut op = Operator::new(Vector3::repeat(10.0), Vector3::zeros(), tr);
        op.reflex_share = 0.25;
        let q = Vector3::repeat(0.1);
        let sensed = (Vector3::zeros(), Vector3::zeros());
        // intrinsic 0.75·10·(0 − 0.1) + reflex 0.25·10·(0 − 0)
        let t = op.torque(1.0, 1.0, &q, &Vector3::zeros(), &sensed);
        assert!((t[0] + 0.75).abs() < 1e-12, "{t:?}");
        op.tremor = Vector3::repeat(0.01);
        let peak = (0..1000)
            .map(|k| op.target(k as f64 * 1e-3, 1.0).0[1].abs())
            .fold(0.0, f64::max);
        assert!((peak - 0.01).abs() < 1e-4, "{peak}");
        // a paused script has no tremor
        assert_eq!(op.target(0.3, 0.0).0, Vector3::zeros());
    }
}
