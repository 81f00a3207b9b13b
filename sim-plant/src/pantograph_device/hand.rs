//! The operator's hand on the twin pantograph, in Cartesian space: a
//! spring-damper between the handle and a scripted target pose, and the
//! clutch push-button under the thumb (001 footnote 1).

use nalgebra::{Isometry3, SVector, Translation3, UnitQuaternion, Vector3};

/// A twist `[v; ω]` or a wrench `[f; m]`, base frame.
pub type Twist = SVector<f64, 6>;

/// A scripted target: waypoints `(t [s], pose)` joined by minimum-jerk
/// segments (position along the straight line, rotation along the geodesic,
/// both with the profile `10 s³ − 15 s⁴ + 6 s⁵`), held before the first and
/// after the last; and the intervals `[t_press, t_release)` during which the
/// button is held down.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CartesianScript {
    /// Waypoints, sorted by time.
    pub waypoints: Vec<(f64, Isometry3<f64>)>,
    /// Button-pressed intervals `(from, until)` (s).
    pub button: Vec<(f64, f64)>,
}

impl CartesianScript {
    /// A script holding `pose` for ever, button up.
    pub fn hold(pose: Isometry3<f64>) -> Self {
        Self {
            waypoints: vec![(0.0, pose)],
            button: Vec::new(),
        }
    }

    /// Target pose and twist at time `t` (s).
    pub fn sample(&self, t: f64) -> (Isometry3<f64>, Twist) {
        let Some(&(t_first, first)) = self.waypoints.first() else {
            return (Isometry3::identity(), Twist::zeros());
        };
        if t <= t_first {
            return (first, Twist::zeros());
        }
        for seg in self.waypoints.windows(2) {
            let ((t0, a), (t1, b)) = (seg[0], seg[1]);
            if t < t1 {
                let d = t1 - t0;
                let s = (t - t0) / d;
                let p = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
                let dp = 30.0 * s * s * (1.0 - s) * (1.0 - s) / d;
                let dx = b.translation.vector - a.translation.vector;
                let rot = (b.rotation * a.rotation.inverse()).scaled_axis();
                let pose = Isometry3::from_parts(
                    Translation3::from(a.translation.vector + dx * p),
                    UnitQuaternion::from_scaled_axis(rot * p) * a.rotation,
                );
                let (v, w) = (dx * dp, rot * dp);
                return (pose, Twist::from([v.x, v.y, v.z, w.x, w.y, w.z]));
            }
        }
        (self.waypoints[self.waypoints.len() - 1].1, Twist::zeros())
    }

    /// Whether the button is down at `t` (s).
    pub fn pressed(&self, t: f64) -> bool {
        self.button.iter().any(|&(a, b)| t >= a && t < b)
    }
}

/// The hand: `f = K_p (p_t − p) + B_p (v_t − v)`,
/// `m = K_r log(R_t Rᵀ) + B_r (ω_t − ω)` on the handle's centre `O8`.
#[derive(Debug, Clone, PartialEq)]
pub struct CartesianHand {
    /// Translational stiffness (N/m); a relaxed human grip is a few hundred.
    pub stiffness: f64,
    /// Translational damping (N·s/m).
    pub damping: f64,
    /// Rotational stiffness (N·m/rad).
    pub rotational_stiffness: f64,
    /// Rotational damping (N·m·s/rad).
    pub rotational_damping: f64,
    /// Where the operator wants the handle.
    pub script: CartesianScript,
}

impl CartesianHand {
    /// A relaxed grip (300 N/m, 5 N·s/m, 0.5 N·m/rad, 0.02 N·m·s/rad: the
    /// order of a human hand's measured grip impedance) following `script`.
    pub fn relaxed(script: CartesianScript) -> Self {
        Self {
            stiffness: 300.0,
            damping: 5.0,
            rotational_stiffness: 0.5,
            rotational_damping: 0.02,
            script,
        }
    }

    /// No hand on the handle.
    pub fn none() -> Self {
        Self {
            stiffness: 0.0,
            damping: 0.0,
            rotational_stiffness: 0.0,
            rotational_damping: 0.0,
            script: CartesianScript::default(),
        }
    }

    /// The wrench on the handle at time `t` (s) with the handle at `pose`
    /// moving with `twist`.
    pub fn wrench(&self, t: f64, pose: &Isometry3<f64>, twist: &Twist) -> Twist {
        if self.stiffness == 0.0
            && self.damping == 0.0
            && self.rotational_stiffness == 0.0
            && self.rotational_damping == 0.0
        {
            return Twist::zeros();
        }
        let (target, target_twist) = self.script.sample(t);
        let dp = target.translation.vector - pose.translation.vector;
        let dr = (target.rotation * pose.rotation.inverse()).scaled_axis();
        let v = Vector3::new(twist[0], twist[1], twist[2]);
        let w = Vector3::new(twist[3], twist[4], twist[5]);
        let vt = Vector3::new(target_twist[0], target_twist[1], target_twist[2]);
        let wt = Vector3::new(target_twist[3], target_twist[4], target_twist[5]);
        let f = dp * self.stiffness + (vt - v) * self.damping;
        let m = dr * self.rotational_stiffness + (wt - w) * self.rotational_damping;
        Twist::from([f.x, f.y, f.z, m.x, m.y, m.z])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_script_moves_with_minimum_jerk_and_its_twist_is_the_derivative() {
        let a = Isometry3::translation(0.25, 0.0, 0.2);
        let b = Isometry3::from_parts(
            Translation3::new(0.3, 0.05, 0.18),
            UnitQuaternion::from_euler_angles(0.2, -0.1, 0.3),
        );
        let s = CartesianScript {
            waypoints: vec![(1.0, a), (2.0, b)],
            button: vec![(0.5, 0.7)],
        };
        assert_eq!(s.sample(0.0).0, a);
        assert!((s.sample(3.0).0.translation.vector - b.translation.vector).norm() < 1e-12);
        let h = 1e-6;
        let (p0, tw) = s.sample(1.4);
        let (pp, _) = s.sample(1.4 + h);
        let (pm, _) = s.sample(1.4 - h);
        let v = (pp.translation.vector - pm.translation.vector) / (2.0 * h);
        let w = (pp.rotation * pm.rotation.inverse()).scaled_axis() / (2.0 * h);
        assert!((v - Vector3::new(tw[0], tw[1], tw[2])).norm() < 1e-6);
        assert!((w - Vector3::new(tw[3], tw[4], tw[5])).norm() < 1e-6);
        assert!(p0.translation.vector.x > 0.25 && p0.translation.vector.x < 0.3);
        assert!(s.pressed(0.6) && !s.pressed(0.7) && !s.pressed(0.4));
    }

    #[test]
    fn the_hand_pulls_towards_its_target() {
        let h =
            CartesianHand::relaxed(CartesianScript::hold(Isometry3::translation(0.3, 0.0, 0.2)));
        let w = h.wrench(
            0.0,
            &Isometry3::translation(0.29, 0.0, 0.2),
            &Twist::zeros(),
        );
        assert!((w[0] - 3.0).abs() < 1e-12 && w.fixed_rows::<5>(1).norm() < 1e-12);
        assert_eq!(
            CartesianHand::none().wrench(0.0, &Isometry3::identity(), &Twist::repeat(1.0)),
            Twist::zeros()
        );
    }
}
