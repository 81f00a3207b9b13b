//! The twin pantograph's geometry, its home pose and the zero of its roll
//! encoder.

use super::{inverse, PantographError, Side};
use crate::kinematics::dh::{DhChain, DhLink};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::FRAC_PI_2;

/// Geometry of the twin pantograph.
///
/// Defaults: the heights and layer offset are Table 3.1's; `l8 = 8 cm` is half
/// the 16 cm tip spacing (eq 3.14). The link lengths `l1..l5` are not in the
/// text (their figure was lost, ERRATA 4): the defaults are a symmetric
/// pantograph with base pivots 5 cm apart, 18 cm proximal and 22 cm distal
/// links, chosen (not measured) so that the handle's centre reaches about
/// ±10 cm forward-back, ±15 cm sideways and ±8 cm in height around a home
/// 25 cm in front of the base line, the order of a hand-held haptic
/// device's workspace; with these lengths the five-bar always closes
/// (`2 l1 + l2 + l5 < l3 + l4`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PantographParams {
    /// Half the spacing of the base pivots `O1`, `O5` (m). Default 0.025.
    pub l1: f64,
    /// Proximal link on `q3`, from `O1` to `O2` (m). Default 0.18.
    pub l2: f64,
    /// Distal link from `O2` to the tip (m). Default 0.22.
    pub l3: f64,
    /// Distal link from `O4` to the tip (m). Default 0.22.
    pub l4: f64,
    /// Proximal link on `q2`, from `O5` to `O4` (m). Default 0.18.
    pub l5: f64,
    /// Half the handle between the tips, tip to `O8` (m). Default 0.08.
    pub l8: f64,
    /// Height of the bottom pantograph's plane above the base (m). Default 0.1475.
    pub height_bottom: f64,
    /// Height of the top pantograph's plane above the base (m). Default 0.3075.
    pub height_top: f64,
    /// Layer offset of link 3 along the plane normal (m), Table 3.1's 4.5 cm.
    pub layer_offset: f64,
    /// Relative tolerance of the tip-distance check (§3.2). Default 0.1.
    pub tip_tolerance: f64,
    /// Distance of the home pose's `O8` in front of the base (m), see
    /// [`Self::home`]. Default 0.25.
    pub home_reach: f64,
    /// Zero of the roll encoder (rad): the wrist angle `θ4` about `k5`,
    /// measured from link 3 (`A7 = R_z(θ4)`), at which the roll motor `q4`
    /// reads zero, `θ4 = q4 + roll_zero`. The roll motor rides on link 3
    /// (001 eq 3.38: `q̇7 = θ̇4`), so its reading is relative to a link that
    /// is not along the base's `x` axis at home; 001 gives no encoder zero.
    /// The default is the calibration convention that `q4 = 0` at
    /// [`Self::home`] (handle vertical, `i8 = x_b`): `θ4` there, 0.87 rad
    /// with the default lengths ([`Self::with_home_roll_zero`] recomputes it
    /// for other lengths). Without it the roll read 0.87 rad at home.
    pub roll_zero: f64,
}

impl Default for PantographParams {
    fn default() -> Self {
        Self {
            l1: 0.025,
            l2: 0.18,
            l3: 0.22,
            l4: 0.22,
            l5: 0.18,
            l8: 0.08,
            height_bottom: 0.1475,
            height_top: 0.3075,
            layer_offset: 0.045,
            tip_tolerance: 0.1,
            home_reach: 0.25,
            roll_zero: 0.0,
        }
        .with_home_roll_zero()
    }
}

impl PantographParams {
    /// The same device with every length multiplied by `factor` (100 gives
    /// centimetres), for the unit-independence tests. Angles, the roll zero
    /// among them, are unchanged (the scaled device is similar).
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            l1: self.l1 * factor,
            l2: self.l2 * factor,
            l3: self.l3 * factor,
            l4: self.l4 * factor,
            l5: self.l5 * factor,
            l8: self.l8 * factor,
            height_bottom: self.height_bottom * factor,
            height_top: self.height_top * factor,
            layer_offset: self.layer_offset * factor,
            home_reach: self.home_reach * factor,
            ..*self
        }
    }

    /// The home pose: `O8` [`Self::home_reach`] in front of the base on its
    /// `x` axis, midway between the planes, the handle vertical (`j8` down)
    /// and `i8 = x_b`.
    pub fn home(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(
                self.home_reach,
                0.0,
                (self.height_top + self.height_bottom) / 2.0,
            ),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -FRAC_PI_2),
        )
    }

    /// The same device with [`Self::roll_zero`] set so that the roll reads
    /// zero at [`Self::home`]; unchanged if home is out of reach.
    pub fn with_home_roll_zero(self) -> Self {
        let raw = Self {
            roll_zero: 0.0,
            ..self
        };
        match inverse(&raw, &raw.home()) {
            Ok(q) => Self {
                roll_zero: q[6],
                ..self
            },
            Err(_) => self,
        }
    }

    /// Check that every length is finite and positive (the layer offset may be
    /// zero) and the tolerance lies in `(0, 1)`.
    ///
    /// # Errors
    /// [`PantographError::BadParameter`] naming the first bad value.
    pub fn validate(&self) -> Result<(), PantographError> {
        let lengths = [
            ("l1", self.l1),
            ("l2", self.l2),
            ("l3", self.l3),
            ("l4", self.l4),
            ("l5", self.l5),
            ("l8", self.l8),
        ];
        for (name, value) in lengths {
            if !(value.is_finite() && value > 0.0) {
                return Err(PantographError::BadParameter { name, value });
            }
        }
        for (name, value) in [
            ("height_bottom", self.height_bottom),
            ("height_top", self.height_top),
            ("layer_offset", self.layer_offset),
            ("home_reach", self.home_reach),
            ("roll_zero", self.roll_zero),
        ] {
            if !value.is_finite() {
                return Err(PantographError::BadParameter { name, value });
            }
        }
        let t = self.tip_tolerance;
        if !(t > 0.0 && t < 1.0) {
            return Err(PantographError::BadParameter {
                name: "tip_tolerance",
                value: t,
            });
        }
        Ok(())
    }

    /// The pseudo-serial chain of one pantograph (Table 3.1 as read in the
    /// module documentation); its joint vector is `[0, q1, q3, θ3, 0, 0]`.
    pub fn chain(&self, side: Side) -> DhChain<6> {
        let (h, off) = match side {
            Side::Top => (self.height_top, self.layer_offset),
            Side::Bottom => (self.height_bottom, -self.layer_offset),
        };
        let link = |d, a, alpha| DhLink {
            d,
            a,
            alpha,
            offset: 0.0,
        };
        DhChain {
            links: [
                link(h, 0.0, -FRAC_PI_2),
                link(self.l1, 0.0, FRAC_PI_2),
                link(0.0, self.l2, 0.0),
                link(off, self.l3, 0.0),
                link(0.0, 0.0, 0.0),
                link(-off, 0.0, 0.0),
            ],
        }
    }
}
