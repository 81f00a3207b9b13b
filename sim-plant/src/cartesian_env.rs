//! Environments in Cartesian space for the 6-DOF system (001 chapter 5): the
//! compliant box lid of §5.1, which yields at about 7 N, and the stiff surface
//! of §5.2 that the tool glides along ("writing"). Each returns the wrench it
//! applies to the tool point, `[F; M]` in the base frame (the moment is zero:
//! a point contact at the tool), from the tool position and velocity; the
//! true force is exposed for evaluation only.

use crate::coulomb;
use nalgebra::{SVector, Vector3};

/// The wrench of a point force.
fn wrench(f: Vector3<f64>) -> SVector<f64, 6> {
    SVector::<f64, 6>::from([f.x, f.y, f.z, 0.0, 0.0, 0.0])
}

/// A horizontal lid at height `surface` that the tool presses down on: an
/// elastic spring-damper up to `yield_force`, then plastic: the lid gives way
/// and its surface follows the tool down, holding `yield_force`, and stays
/// where it was pushed (cardboard does not spring back).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxLid {
    /// Height of the lid's surface (m); moves down as it yields.
    pub surface: f64,
    /// Elastic stiffness (N/m).
    pub stiffness: f64,
    /// Damping (N·s/m).
    pub damping: f64,
    /// Force at which it yields (N), about 7 N in 001 §5.1.
    pub yield_force: f64,
}

impl BoxLid {
    /// The lid of 001 §5.1 at height `surface` (m): 1500 N/m, 20 N·s/m, 7 N.
    pub fn new(surface: f64) -> Self {
        Self {
            surface,
            stiffness: 1500.0,
            damping: 20.0,
            yield_force: 7.0,
        }
    }

    /// The wrench on the tool at `p` moving at `v` (m, m/s), and the
    /// plastic update of the lid.
    pub fn wrench(&mut self, p: &Vector3<f64>, v: &Vector3<f64>) -> SVector<f64, 6> {
        let depth = self.surface - p.z;
        if depth <= 0.0 {
            return SVector::zeros();
        }
        let elastic = self.stiffness * depth;
        if elastic > self.yield_force {
            self.surface = p.z + self.yield_force / self.stiffness;
        }
        let depth = self.surface - p.z;
        let f = (self.stiffness * depth - self.damping * v.z).clamp(0.0, self.yield_force);
        wrench(Vector3::new(0.0, 0.0, f))
    }
}

/// A rigid plane the tool slides on: normal spring-damper and Coulomb
/// friction along the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StiffSurface {
    /// A point of the plane (m).
    pub point: Vector3<f64>,
    /// Unit normal pointing out of the surface, towards the tool.
    pub normal: Vector3<f64>,
    /// Stiffness (N/m).
    pub stiffness: f64,
    /// Damping (N·s/m).
    pub damping: f64,
    /// Friction coefficient.
    pub friction: f64,
}

impl StiffSurface {
    /// A table top at height `z` (m): 5e4 N/m, 300 N·s/m, μ = 0.3.
    pub fn table(z: f64) -> Self {
        Self {
            point: Vector3::new(0.0, 0.0, z),
            normal: Vector3::z(),
            stiffness: 5e4,
            damping: 300.0,
            friction: 0.3,
        }
    }

    /// The wrench on the tool at `p` moving at `v` (m, m/s).
    pub fn wrench(&self, p: &Vector3<f64>, v: &Vector3<f64>) -> SVector<f64, 6> {
        let depth = (self.point - p).dot(&self.normal);
        if depth <= 0.0 {
            return SVector::zeros();
        }
        let vn = v.dot(&self.normal);
        let fn_ = (self.stiffness * depth - self.damping * vn).max(0.0);
        let vt = v - vn * self.normal;
        let speed = vt.norm();
        let ft = if speed > 0.0 {
            -vt / speed * coulomb(self.friction * fn_, speed)
        } else {
            Vector3::zeros()
        };
        wrench(fn_ * self.normal + ft)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lid_yields_at_its_force_and_stays_pushed_in() {
        let mut lid = BoxLid::new(0.2);
        let still = Vector3::zeros();
        let f1 = lid.wrench(&Vector3::new(0.4, 0.0, 0.199), &still)[2];
        assert!((f1 - 1.5).abs() < 1e-9, "{f1}");
        // 2 cm in: far past 7 N elastic, so it yields and holds 7 N.
        let f2 = lid.wrench(&Vector3::new(0.4, 0.0, 0.18), &still)[2];
        assert!(
            (f2 - 7.0).abs() < 1e-9 && lid.surface < 0.2,
            "{f2} {}",
            lid.surface
        );
        // Back up by 1 cm: out of contact, and the lid stays down.
        assert_eq!(lid.wrench(&Vector3::new(0.4, 0.0, 0.19), &still)[2], 0.0);
        assert!(lid.surface < 0.19);
    }

    #[test]
    fn the_surface_pushes_out_and_friction_opposes_sliding() {
        let s = StiffSurface::table(0.1);
        let w = s.wrench(
            &Vector3::new(0.4, 0.0, 0.099),
            &Vector3::new(0.05, 0.0, 0.0),
        );
        assert!((w[2] - 50.0).abs() < 1e-9, "{w}");
        // μ F_n against the motion (smooth Coulomb, nearly saturated at 5 cm/s).
        assert!(w[0] < -0.29 * 50.0 && w[0] > -0.3 * 50.0 - 1e-9, "{w}");
        assert_eq!(
            s.wrench(&Vector3::new(0.4, 0.0, 0.11), &Vector3::zeros()),
            SVector::<f64, 6>::zeros()
        );
    }
}
