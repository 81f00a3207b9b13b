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
#[derive(Debug, Clone, PartialEq)]
pub struct Operator {
    /// Hand stiffness per joint (N·m/rad).
    pub stiffness: Vector3<f64>,
    /// Hand damping per joint (N·m·s/rad).
    pub damping: Vector3<f64>,
    /// Where the operator wants the leader to be.
    pub trajectory: Trajectory,
}

impl Operator {
    /// Hand torque on the leader (N·m) at script time `t` (s) for leader state
    /// `q, qd`, with the script played `rate` times faster than real time:
    /// `τ_h = K_h (θ_t − θ) + B_h (rate·θ̇_t − θ̇)`.
    pub fn torque(&self, t: f64, rate: f64, q: &Vector3<f64>, qd: &Vector3<f64>) -> Vector3<f64> {
        let (qt, qdt) = self.trajectory.sample(t);
        self.stiffness.component_mul(&(qt - q)) + self.damping.component_mul(&(qdt * rate - qd))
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
}
