//! The CRS A465 of 001 (Table 2.1, ERRATA 1 and 3): its DH chain in SI, its
//! joint limits, and the inverse kinematics with all eight solutions
//! (001 §2.4: decoupling at the wrist centre, 2 waist × 2 elbow × 2 wrist
//! configurations).
//!
//! The arm's algebra is derived here from Table 2.1 itself rather than copied
//! from eqs 2.6-2.29, whose angle offsets depend on the frames of figures the
//! text lost: with `φ2 = θ2 − π/2`, `ψ = θ3 + π/2`, the wrist centre is
//! `P = (r cos θ1, r sin θ1, d1 − h)` with
//! `r = a2 cos φ2 + d4 cos(φ2 + ψ)` and `h = a2 sin φ2 + d4 sin(φ2 + ψ)`, a
//! planar two-link arm of lengths `a2` (upper arm) and `d4` (forearm). The
//! wrist of Table 2.1 (`α4 = +π/2`, `α5 = −π/2`) is `³₆R = R_z(θ4) R_y(−θ5)
//! R_z(θ6)`; eq 2.30 is printed for `R_y(+θ5)`, so eqs 2.33-2.36 hold here
//! with the sign of θ5 exchanged. `θ5 = atan2(±√(1 − U33²), U33)` (ERRATA 2).
//! Every solution is checked by forward kinematics in the tests.
//!
//! Singularities, as 001 §2.4.4: the wrist centre on the waist axis keeps the
//! previous `θ1`; `θ5 = 0` splits `θ4 + θ6` equally between the two joints.

use super::dh::{rotation, DhChain, DhLink};
use nalgebra::{Isometry3, SVector, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

/// Joint vector of the CRS A465 (rad), the `θ1..θ6` of Table 2.1.
pub type Joints = SVector<f64, 6>;

/// Table 2.1 of 001 in metres (the table is in centimetres).
pub fn chain() -> DhChain<6> {
    let cm = 0.01;
    DhChain {
        links: [
            DhLink {
                d: 33.02 * cm,
                a: 0.0,
                alpha: -FRAC_PI_2,
                offset: 0.0,
            },
            DhLink {
                d: 0.0,
                a: 30.48 * cm,
                alpha: 0.0,
                offset: -FRAC_PI_2,
            },
            DhLink {
                d: 0.0,
                a: 0.0,
                alpha: -FRAC_PI_2,
                offset: 0.0,
            },
            DhLink {
                d: 33.02 * cm,
                a: 0.0,
                alpha: FRAC_PI_2,
                offset: 0.0,
            },
            DhLink {
                d: 0.0,
                a: 0.0,
                alpha: -FRAC_PI_2,
                offset: 0.0,
            },
            DhLink {
                d: 12.7 * cm,
                a: 0.0,
                alpha: 0.0,
                offset: 0.0,
            },
        ],
    }
}

/// Joint limits (rad), `(min, max)`: the ranges CRS publishes for the A465
/// (waist ±175°, shoulder ±90°, elbow ±110°, wrist yaw ±180°, pitch ±105°,
/// roll ±180°). 001 does not list them; they are configurable where the arm
/// is assembled.
pub fn limits() -> (Joints, Joints) {
    let deg = PI / 180.0;
    let max = Joints::from([175.0, 90.0, 110.0, 180.0, 105.0, 180.0]) * deg;
    (-max, max)
}

/// Waist configuration: facing the wrist centre, or turned away from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Waist {
    /// `θ1 = atan2(P_y, P_x)`.
    Front,
    /// `θ1 = atan2(P_y, P_x) + π`.
    Back,
}

/// Elbow configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Elbow {
    /// `ψ ≥ 0`.
    Up,
    /// `ψ < 0`.
    Down,
}

/// Wrist configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Wrist {
    /// `θ5 ≥ 0`.
    NoFlip,
    /// `θ5 < 0` (θ4 and θ6 turned by π).
    Flip,
}

/// One of the eight solutions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solution {
    /// The joint angles (rad); NaN where the pose is out of reach.
    pub q: Joints,
    /// Reachable and within the joint limits.
    pub feasible: bool,
    /// Waist configuration.
    pub waist: Waist,
    /// Elbow configuration.
    pub elbow: Elbow,
    /// Wrist configuration.
    pub wrist: Wrist,
    /// A singular case decided by 001's rule (waist axis, or θ5 = 0).
    pub singular: bool,
}

/// Below this `|sin θ5|` the wrist is treated as singular (θ5 = 0): above
/// the ~1e-8 that round-off leaves in `√(1 − U33²)` at an exact `θ5 = 0`,
/// and small enough that the pose error of the rule (at most this angle) is
/// negligible.
const WRIST_SINGULAR: f64 = 1e-7;
/// Below this distance (m) from the waist axis the wrist centre is on it.
const WAIST_SINGULAR: f64 = 1e-9;

/// Wrap an angle to `(−π, π]`.
fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

/// All eight inverse-kinematics solutions for the tool pose `target`
/// (001 §2.4), in the order waist × elbow × wrist; `previous` is the current
/// joint vector, used at the singularities.
pub fn inverse(target: &Isometry3<f64>, previous: &Joints) -> [Solution; 8] {
    let c = chain();
    let (d1, a2, d4, d6) = (c.links[0].d, c.links[1].a, c.links[3].d, c.links[5].d);
    let rd = rotation(target);
    let pc = target.translation.vector - d6 * (rd * Vector3::z());
    let (lo, hi) = limits();
    let radial = pc.x.hypot(pc.y);
    let waist_singular = radial < WAIST_SINGULAR;
    let base = if waist_singular {
        previous[0]
    } else {
        pc.y.atan2(pc.x)
    };
    let mut out = [Solution {
        q: Joints::repeat(f64::NAN),
        feasible: false,
        waist: Waist::Front,
        elbow: Elbow::Up,
        wrist: Wrist::NoFlip,
        singular: false,
    }; 8];
    let mut n = 0;
    for waist in [Waist::Front, Waist::Back] {
        let (theta1, r) = match waist {
            Waist::Front => (wrap(base), radial),
            Waist::Back => (wrap(base + PI), -radial),
        };
        let h = d1 - pc.z;
        let cos_psi = (r * r + h * h - a2 * a2 - d4 * d4) / (2.0 * a2 * d4);
        for elbow in [Elbow::Up, Elbow::Down] {
            let reachable = cos_psi.abs() <= 1.0 + 1e-12;
            let psi = cos_psi.clamp(-1.0, 1.0).acos() * if elbow == Elbow::Up { 1.0 } else { -1.0 };
            let phi2 = h.atan2(r) - (d4 * psi.sin()).atan2(a2 + d4 * psi.cos());
            let (theta2, theta3) = (wrap(phi2 + FRAC_PI_2), wrap(psi - FRAC_PI_2));
            // U = ³₀R R_d with the arm's first three frames.
            let arm = Joints::from([theta1, theta2, theta3, 0.0, 0.0, 0.0]);
            let r03 = rotation(&c.frames(&arm)[2]);
            let u = r03.transpose() * rd;
            let s5 = (1.0 - u[(2, 2)] * u[(2, 2)]).max(0.0).sqrt();
            for wrist in [Wrist::NoFlip, Wrist::Flip] {
                let (theta4, theta5, theta6, wrist_singular) = if s5 < WRIST_SINGULAR {
                    // ³₆R = R_z(θ4 + θ6) (or with R_y(π) when U33 = −1).
                    let sum = u[(1, 0)].atan2(u[(0, 0)]);
                    let t5 = if u[(2, 2)] > 0.0 { 0.0 } else { PI };
                    (wrap(sum / 2.0), t5, wrap(sum / 2.0), true)
                } else {
                    let t5 = s5.atan2(u[(2, 2)]);
                    match wrist {
                        // R_y(−θ5): U13 = −c4 s5, U23 = −s4 s5, U31 = s5 c6, U32 = −s5 s6.
                        Wrist::NoFlip => (
                            (-u[(1, 2)]).atan2(-u[(0, 2)]),
                            t5,
                            (-u[(2, 1)]).atan2(u[(2, 0)]),
                            false,
                        ),
                        Wrist::Flip => (
                            u[(1, 2)].atan2(u[(0, 2)]),
                            -t5,
                            u[(2, 1)].atan2(-u[(2, 0)]),
                            false,
                        ),
                    }
                };
                let q = Joints::from([theta1, theta2, theta3, theta4, theta5, theta6]);
                let within = (0..6).all(|i| q[i] >= lo[i] - 1e-12 && q[i] <= hi[i] + 1e-12);
                out[n] = Solution {
                    q: if reachable {
                        q
                    } else {
                        Joints::repeat(f64::NAN)
                    },
                    feasible: reachable && within,
                    waist,
                    elbow,
                    wrist,
                    singular: waist_singular || wrist_singular,
                };
                n += 1;
            }
        }
    }
    out
}

/// The feasible solution with the least total joint motion `Σ|q − q_prev|`
/// from `previous` (001 §4.2.1), or `None`: then the arm must not move.
pub fn select(solutions: &[Solution; 8], previous: &Joints) -> Option<usize> {
    solutions
        .iter()
        .enumerate()
        .filter(|(_, s)| s.feasible)
        .map(|(i, s)| (i, (s.q - previous).abs().sum()))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}

#[cfg(test)]
mod tests;
