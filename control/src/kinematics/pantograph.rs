//! The twin-pantograph master of 001 (chapter 3): forward kinematics of each
//! five-bar linkage through its pseudo-serial equivalent (eqs 3.1-3.4,
//! Table 3.1), the tip-distance consistency check, the end-effector frame and
//! its passive wrist (eqs 3.5-3.9, `A7..A10`), the pose (eq 3.10), and the
//! inverse kinematics the tests and simulators use. The Jacobian is in
//! [`jacobian`].
//!
//! # The reading taken of the garbled text
//!
//! * **Table 3.1.** The θ column is printed one row above where it belongs
//!   (the joint variable `θ2 = q3` sits on the row with `a = l3`, not `l2`).
//!   Shifted down by one, each pantograph is the six-row chain
//!   `A0 = (d = h, α = −π/2)` (fixed: `h` = 14.75 cm bottom, 30.75 cm top),
//!   `A1 = (θ1 = q1, d = l1, α = π/2)`, `A2 = (θ2 = q3, a = l2)`,
//!   `A3 = (θ3, d = ±4.5 cm, a = l3)`, `A4 = I`, `A5 = (d = ∓4.5 cm)`, whose
//!   two layer offsets cancel at the tip. So `q1` tilts the pantograph's plane
//!   about its base line (the base `y` axis, through the pivot `O1` at
//!   `y = l1` and the pivot `O5` at `y = −l1`), and at `q1 = 0` the plane is
//!   horizontal with the linkage reaching forward (`+x`). The 16 cm between
//!   the planes is `30.75 − 14.75`.
//! * **Planar angles.** `q2`, `q3` are measured in the plane frame `p`
//!   (after `A1`) from `x_p` about `z_p`, so that `θ2 = q3` holds literally.
//!   Eqs 3.0-3.3 put the base line along their planar `i` axis instead; that
//!   frame is the reflection `i ↔ y_p`, `j ↔ x_p` of ours, which reverses the
//!   sign of every planar angle. The five-bar is assembled with both elbows
//!   out and the tip forward of the line `O2 O4`:
//!   `θ3 = atan2(O4 − O2) + γ2 − q3`, which is the thesis's
//!   `θ3 = π − γ1 − γ2` written in our orientation (`= −(π − γ1 − γ2)` with
//!   `γ1` the signed angle from link 2 to `O42` and `γ2` of eq 3.3). The
//!   half-angle formula 3.1 and the sign rule 3.2 are replaced by `atan2`,
//!   which is the same angle with its sign and has no 0/0 case.
//! * **The tip spacing and `l8`.** Eq 3.14 maps the top tip to
//!   `O8 − l8 j8` and the bottom tip to `O8 + l8 j8`, so `O8` is the midpoint
//!   of the 16 cm handle and `l8 = 8 cm`; the check of §3.2 is
//!   `0.9 · 2 l8 < ‖O5bar − O5bar,b‖ < 1.1 · 2 l8` (14.4..17.6 cm).
//! * **End-effector frame and wrist.** `A7..A10` are not consistent with the
//!   axis numbering of the text, so the wrist is built from what the text
//!   says of its axes: the roll motor `q4` turns about `k5` (the top plane's
//!   normal, `z` of the top chain's last frame, which rides on link 3), the
//!   passive `q5` about `k6 ⟂ k5` and `q6` about `k7 ∥ j8 × k6` (eq 3.5),
//!   and the handle lies along `j8`:
//!   `⁰₈R = ⁰₅R R_z(q4) R_x(q5) R_y(q6) R_x(−π/2)`, whose `j` column is the
//!   handle direction (pointing down, as §3.2 assumes: at home `i8 = x_b`
//!   when link 3 points forward). `q5`, `q6` follow in closed form from `j8`
//!   (with `cos q6 > 0`), replacing the half-angle rules 3.6-3.9; `O8` is
//!   `l8` along `j8` from the top tip (`A10`).
//! * **The roll's zero.** The roll motor rides on link 3 (eq 3.38,
//!   `q̇7 = θ̇4`), so the wrist angle is `θ4 = q4 + roll_zero`, with the
//!   encoder zero [`PantographParams::roll_zero`] chosen so that `q4 = 0`
//!   at the home pose ([`PantographParams::home`]).
//! * **Link lengths** (ERRATA 4 of 001): not in the text; see
//!   [`PantographParams`].
//!
//! Lengths are in the unit of [`PantographParams`] (metres by default; the
//! tests also run the whole chain in centimetres).

mod inverse;
pub mod jacobian;
mod params;

pub use inverse::{five_bar_inverse, inverse};
pub use params::PantographParams;

use nalgebra::{Isometry3, Point2, SVector, Translation3, UnitQuaternion, Vector2, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

/// The seven active joints (rad) in the order of eq 3.11:
/// `[q1, q2, q3, q1b, q2b, q3b, q4]` (top pantograph, bottom pantograph, roll).
pub type Joints = SVector<f64, 7>;

/// Which of the two five-bar linkages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The upper pantograph (`q1, q2, q3`).
    Top,
    /// The lower pantograph (`q1b, q2b, q3b`).
    Bottom,
}

/// Which configuration made a pantograph's map degenerate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Singularity {
    /// A proximal and its distal link are aligned (`sin θ3 ≈ 0`: the linkage
    /// fully stretched or folded back): the tip cannot move along that
    /// link pair, and the joint rate for such a motion is unbounded.
    LinksAligned,
    /// The two distal links are aligned: the closure loses a constraint.
    DistalAligned,
    /// The tip lies on the tilt axis `q1`, which cannot move it out of plane.
    TipOnTiltAxis,
    /// The handle lies in the top plane (`cos q6 ≈ 0`): the passive wrist is
    /// at gimbal lock.
    Gimbal,
}

/// Why the twin pantograph's kinematics refused a joint vector. A station
/// turns any of these into a sensor fault (safe state), never a panic.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PantographError {
    /// A parameter is out of its range.
    #[error("twin pantograph: parameter `{name}` = {value} is not allowed")]
    BadParameter {
        /// Field of [`PantographParams`].
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A joint reading or a pose component is NaN or infinite.
    #[error("twin pantograph: input {index} is not finite")]
    NotFinite {
        /// Index into the joint vector (or pose components).
        index: usize,
    },
    /// The five-bar of `side` cannot close: its elbows are farther apart than
    /// the distal links reach (or closer than their difference).
    #[error("twin pantograph {side:?}: the five-bar cannot close, elbows {elbow_distance} apart")]
    NoClosure {
        /// Which pantograph.
        side: Side,
        /// `‖O42‖` (length unit of the parameters).
        elbow_distance: f64,
    },
    /// The two computed tips are not the handle's length apart within the
    /// tolerance (§3.2, 14.4..17.6 cm): inconsistent encoder readings.
    #[error(
        "twin pantograph: tips {distance} apart, outside {min}..{max} (encoder readings inconsistent)"
    )]
    TipDistance {
        /// `‖O5bar − O5bar,b‖`.
        distance: f64,
        /// Lower bound (exclusive).
        min: f64,
        /// Upper bound (exclusive).
        max: f64,
    },
    /// A pose is out of the linkage's reach.
    #[error("twin pantograph {side:?}: the tip target is out of reach")]
    OutOfReach {
        /// Which pantograph.
        side: Side,
    },
    /// The configuration is singular for the map asked for.
    #[error("twin pantograph {side:?}: singular configuration ({kind:?})")]
    Singular {
        /// Which pantograph (`Top` for the wrist).
        side: Side,
        /// What degenerated.
        kind: Singularity,
    },
}

/// Below this, a normalised sine or distance is treated as zero.
pub(crate) const SINGULAR: f64 = 1e-9;

/// One solved five-bar, in its plane frame `p` (origin `O1`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FiveBar {
    /// Plane frame `p` (after `A1`): origin `O1`, `z_p` the plane normal.
    pub plane: Isometry3<f64>,
    /// Elbow `O2` on the `q3` side (plane coordinates).
    pub o2: Point2<f64>,
    /// Elbow `O4` on the `q2` side (plane coordinates).
    pub o4: Point2<f64>,
    /// The tip (plane coordinates).
    pub tip: Point2<f64>,
    /// The pseudo-serial third angle θ3 (rad).
    pub theta3: f64,
    /// The tip frame `⁰₅T` of the pseudo-serial chain (eq 3.4).
    pub tip_frame: Isometry3<f64>,
}

impl FiveBar {
    /// The tip in the base frame (`O5bar`).
    pub fn tip_base(&self) -> Vector3<f64> {
        self.tip_frame.translation.vector
    }

    /// A planar point in the base frame.
    pub fn to_base(&self, p: &Point2<f64>) -> Vector3<f64> {
        (self.plane * nalgebra::Point3::new(p.x, p.y, 0.0)).coords
    }
}

fn dir(a: f64) -> Vector2<f64> {
    Vector2::new(a.cos(), a.sin())
}

fn angle(v: &Vector2<f64>) -> f64 {
    v.y.atan2(v.x)
}

/// Wrap an angle to `(−π, π]`.
pub(crate) fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

/// Forward kinematics of one five-bar from its three joints
/// `(q1, q2, q3)`: θ1 = q1, θ2 = q3, θ3 from the closure (eq 3.3 and
/// `θ3 = π − γ1 − γ2` in the orientation of the module documentation), then
/// the pseudo-serial chain (eq 3.4).
///
/// # Errors
/// [`PantographError::NoClosure`] when the elbows are out of the distal links'
/// reach; [`PantographError::Singular`] with `DistalAligned` when the elbows
/// coincide.
pub fn five_bar(
    params: &PantographParams,
    side: Side,
    q1: f64,
    q2: f64,
    q3: f64,
) -> Result<FiveBar, PantographError> {
    let p = params;
    let o2 = Point2::from(p.l2 * dir(q3));
    let o4 = Point2::new(0.0, -2.0 * p.l1) + p.l5 * dir(q2);
    let o42 = o2 - o4;
    let d = o42.norm();
    let reach = p.l3 + p.l4;
    if d < SINGULAR * reach {
        return Err(PantographError::Singular {
            side,
            kind: Singularity::DistalAligned,
        });
    }
    // Eq 3.3, with a round-off margin at the closure boundary.
    let cos_g2 = (p.l3 * p.l3 + d * d - p.l4 * p.l4) / (2.0 * p.l3 * d);
    if cos_g2.is_nan() || cos_g2.abs() > 1.0 + 1e-12 {
        return Err(PantographError::NoClosure {
            side,
            elbow_distance: d,
        });
    }
    let gamma2 = cos_g2.clamp(-1.0, 1.0).acos();
    let phi3 = angle(&(-o42)) + gamma2;
    let theta3 = wrap(phi3 - q3);
    let tip = o2 + p.l3 * dir(phi3);
    let frames = p
        .chain(side)
        .frames(&SVector::<f64, 6>::from([0.0, q1, q3, theta3, 0.0, 0.0]));
    Ok(FiveBar {
        plane: frames[1],
        o2,
        o4,
        tip,
        theta3,
        tip_frame: frames[5],
    })
}

/// The solved twin pantograph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwinState {
    /// The top five-bar.
    pub top: FiveBar,
    /// The bottom five-bar.
    pub bottom: FiveBar,
    /// Handle direction `j8`, top tip to bottom tip (unit).
    pub j8: Vector3<f64>,
    /// Passive wrist angles `q5`, `q6` (rad).
    pub q5: f64,
    /// See `q5`.
    pub q6: f64,
    /// Roll `q4` (rad), copied from the joints.
    pub q4: f64,
    /// The wrist angle `θ4 = q4 + roll_zero` about `k5` from link 3 (rad),
    /// [`PantographParams::roll_zero`].
    pub theta4: f64,
    /// End-effector pose `⁰₈T` (eq 3.10's input).
    pub pose: Isometry3<f64>,
}

impl TwinState {
    /// The wrist axes `k5, k6, k7` (unit, base frame), the columns of eq 3.37.
    pub fn wrist_axes(&self) -> [Vector3<f64>; 3] {
        let r5 = self.top.tip_frame.rotation;
        let rolled = r5 * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.theta4);
        let k5 = r5 * Vector3::z();
        let k6 = rolled * Vector3::x();
        let k7 =
            rolled * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.q5) * Vector3::y();
        [k5, k6, k7]
    }

    /// Eq 3.10: `[x, y, z, φ, θ, ψ]`, the position of `O8` and the yaw, pitch
    /// and roll of `⁰₈R = R_z(φ) R_y(θ) R_x(ψ)`.
    pub fn coordinates(&self) -> [f64; 6] {
        let t = self.pose.translation.vector;
        let (roll, pitch, yaw) = self.pose.rotation.euler_angles();
        [t.x, t.y, t.z, yaw, pitch, roll]
    }
}

/// `R_z(θ4) R_x(q5) R_y(q6) R_x(−π/2)`: the wrist from the top tip frame to
/// the end-effector frame (module documentation).
fn wrist(theta4: f64, q5: f64, q6: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta4)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), q5)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), q6)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -FRAC_PI_2)
}

/// Forward kinematics of the twin pantograph (§3.2): both five-bars, the
/// tip-distance check, `j8`, the passive wrist angles and `⁰₈T`.
///
/// # Errors
/// [`PantographError::NotFinite`] for a NaN reading, the five-bar errors of
/// [`five_bar`], [`PantographError::TipDistance`] when the tips are not the
/// handle's length apart within the tolerance, and
/// [`PantographError::Singular`] with `Gimbal` at the wrist's gimbal lock.
pub fn forward(params: &PantographParams, q: &Joints) -> Result<TwinState, PantographError> {
    if let Some(index) = q.iter().position(|v| !v.is_finite()) {
        return Err(PantographError::NotFinite { index });
    }
    let top = five_bar(params, Side::Top, q[0], q[1], q[2])?;
    let bottom = five_bar(params, Side::Bottom, q[3], q[4], q[5])?;
    let diff = bottom.tip_base() - top.tip_base();
    let distance = diff.norm();
    let nominal = 2.0 * params.l8;
    let (min, max) = (
        nominal * (1.0 - params.tip_tolerance),
        nominal * (1.0 + params.tip_tolerance),
    );
    if !(distance > min && distance < max) {
        return Err(PantographError::TipDistance { distance, min, max });
    }
    let j8 = diff / distance;
    let q4 = q[6];
    let theta4 = q4 + params.roll_zero;
    let r5 = top.tip_frame.rotation;
    // w = R_x(q5) R_y(q6) (−e_z) = (−s6, s5 c6, −c5 c6) in the rolled frame.
    let w =
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta4).inverse() * (r5.inverse() * j8);
    let c6 = w.y.hypot(w.z);
    if c6 < 1e-6 {
        return Err(PantographError::Singular {
            side: Side::Top,
            kind: Singularity::Gimbal,
        });
    }
    let q6 = (-w.x).atan2(c6);
    let q5 = w.y.atan2(-w.z);
    let rotation = r5 * wrist(theta4, q5, q6);
    let o8 = top.tip_base() + params.l8 * j8;
    Ok(TwinState {
        top,
        bottom,
        j8,
        q5,
        q6,
        q4,
        theta4,
        pose: Isometry3::from_parts(Translation3::from(o8), rotation),
    })
}

#[cfg(test)]
mod tests;
