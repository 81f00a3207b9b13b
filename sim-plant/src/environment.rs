//! Environment: a one-sided joint-space wall with stiffness and damping.

use nalgebra::Vector3;

/// A wall that one joint meets when it moves past `position` in `direction`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall {
    /// Joint index it acts on (0 base, 1 link 2, 2 end effector).
    pub joint: usize,
    /// Contact position (rad).
    pub position: f64,
    /// +1: blocks motion towards larger angles; −1: towards smaller.
    pub direction: f64,
    /// Contact stiffness (N·m/rad).
    pub stiffness: f64,
    /// Contact damping (N·m·s/rad).
    pub damping: f64,
}

/// Stiffness and damping of the named wall presets `(N·m/rad, N·m·s/rad)`.
pub fn preset(name: &str) -> Option<(f64, f64)> {
    match name {
        // a concrete or steel structure seen through the tool's compliance
        "stiff" => Some((6.0e4, 600.0)),
        // insulation, a sand-bag, a rubber-lined fixture
        "compliant" => Some((6.0e3, 150.0)),
        _ => None,
    }
}

impl Wall {
    /// Reaction torque `τ_e` on each joint (N·m), in the sign of eq 37: positive
    /// opposes motion in +θ. The wall only pushes (never pulls).
    pub fn torque(&self, q: &Vector3<f64>, qd: &Vector3<f64>) -> Vector3<f64> {
        let mut t = Vector3::zeros();
        let pen = self.direction * (q[self.joint] - self.position);
        if pen > 0.0 {
            let rate = self.direction * qd[self.joint];
            let push = (self.stiffness * pen + self.damping * rate).max(0.0);
            t[self.joint] = self.direction * push;
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_sided() {
        let w = Wall {
            joint: 2,
            position: 0.5,
            direction: 1.0,
            stiffness: 1000.0,
            damping: 10.0,
        };
        let z = Vector3::zeros();
        assert_eq!(w.torque(&Vector3::new(0.0, 0.0, 0.4), &z), z);
        let t = w.torque(&Vector3::new(0.0, 0.0, 0.51), &z)[2];
        assert!((t - 10.0).abs() < 1e-9);
        // leaving fast: damping cannot make it pull
        let t = w.torque(
            &Vector3::new(0.0, 0.0, 0.501),
            &Vector3::new(0.0, 0.0, -5.0),
        )[2];
        assert_eq!(t, 0.0);
    }
}
