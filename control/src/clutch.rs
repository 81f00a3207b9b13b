//! Clutching and the start-up procedure of 001 (footnote 1, §4.2.1, §5.6(3)):
//! a push-button on the master's end-effector. While it is pressed the slave
//! reference holds and the master moves freely (like lifting a mouse off its
//! mat); on release the master-slave offset is re-indexed so that the slave
//! reference continues from where it was held, without a jump.
//! Teleoperation starts only when the operator first releases the button
//! with the master inside the dextrous workspace (§5.6(3): the master's
//! power-on rest position lies outside it); until then the slave holds its
//! initial pose. Master translations are scaled by a constant factor before
//! they reach the slave; rotations pass one to one.
//!
//! While engaged, the slave reference is `p_s = p_0 + s p_m`,
//! `R_s = R_m R_0` with the offsets `p_0 = p_held − s p_m,release` and
//! `R_0 = R_m,release⁻¹ R_held` taken at the release: the master's motion
//! since the release, translation and rotation, is applied in the (shared)
//! base frame, so turning the handle about the vertical turns the tool about
//! the vertical whatever the two end-effector frames' conventions (the
//! handle's `j8` points down, the tool's `z`), and the slave's twist is the
//! master's, `[s v_m; ω_m]`. Between two ticks the reference therefore moves
//! by at most `s` times the master's translation and by exactly the master's
//! rotation angle, clutch transitions included.
//! A pure state machine: no clock, no allocation.

use crate::error::{check_range, ControlError};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// Clutch configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClutchParams {
    /// Lower corner of the master's dextrous workspace (m, master base frame).
    /// Default `(0.15, −0.10, 0.17)`: ±10 cm (±6 cm in height) around the
    /// default twin pantograph's home.
    pub workspace_min: Vector3<f64>,
    /// Upper corner (m). Default `(0.35, 0.10, 0.29)`.
    pub workspace_max: Vector3<f64>,
    /// Master-to-slave translation scale (dimensionless, > 0). Default 1.
    pub scale: f64,
}

impl Default for ClutchParams {
    fn default() -> Self {
        Self {
            workspace_min: Vector3::new(0.15, -0.10, 0.17),
            workspace_max: Vector3::new(0.35, 0.10, 0.29),
            scale: 1.0,
        }
    }
}

impl ClutchParams {
    /// Whether `p` (m) lies inside the dextrous workspace (closed box).
    pub fn inside(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.workspace_min[i] && p[i] <= self.workspace_max[i])
    }
}

/// Where the clutch is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Waiting for the first release inside the dextrous workspace; the slave
    /// holds its initial pose.
    Startup,
    /// Teleoperating: the slave follows the master.
    Engaged,
    /// Button pressed: the slave holds, the master moves freely.
    Clutched,
}

/// One tick's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClutchOutput {
    /// The slave's Cartesian reference.
    pub reference: Isometry3<f64>,
    /// The phase after this tick.
    pub phase: Phase,
}

/// The clutch state machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clutch {
    params: ClutchParams,
    phase: Phase,
    pressed: bool,
    held: Isometry3<f64>,
    offset_p: Vector3<f64>,
    offset_r: UnitQuaternion<f64>,
}

impl Clutch {
    /// A clutch in [`Phase::Startup`] holding the slave at `slave` (its pose
    /// at power-on).
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for a scale that is not finite and
    /// positive, or a workspace box with `min > max`.
    pub fn new(params: ClutchParams, slave: Isometry3<f64>) -> Result<Self, ControlError> {
        check_range(
            usize::MAX,
            "clutch.scale",
            params.scale,
            f64::MIN_POSITIVE,
            1e6,
        )?;
        for i in 0..3 {
            let lo = check_range(
                i,
                "clutch.workspace_min",
                params.workspace_min[i],
                -1e6,
                1e6,
            )?;
            check_range(i, "clutch.workspace_max", params.workspace_max[i], lo, 1e6)?;
        }
        Ok(Self {
            params,
            phase: Phase::Startup,
            pressed: false,
            held: slave,
            offset_p: Vector3::zeros(),
            offset_r: UnitQuaternion::identity(),
        })
    }

    /// Back to [`Phase::Startup`] holding `slave` (e.g. after a fault).
    pub fn reset(&mut self, slave: Isometry3<f64>) {
        *self = Self {
            phase: Phase::Startup,
            pressed: false,
            held: slave,
            ..*self
        };
    }

    /// The current phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    fn mapped(&self, master: &Isometry3<f64>) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(self.offset_p + self.params.scale * master.translation.vector),
            master.rotation * self.offset_r,
        )
    }

    fn reindex(&mut self, master: &Isometry3<f64>) {
        self.offset_p =
            self.held.translation.vector - self.params.scale * master.translation.vector;
        self.offset_r = master.rotation.inverse() * self.held.rotation;
    }

    /// One tick: the master's pose `master` and the button state `pressed`.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] (`clutch.master`) for a non-finite master
    /// pose; the state is then left unchanged.
    pub fn step(
        &mut self,
        master: &Isometry3<f64>,
        pressed: bool,
    ) -> Result<ClutchOutput, ControlError> {
        let t = master.translation.vector;
        for (i, v) in t.iter().chain(master.rotation.coords.iter()).enumerate() {
            check_range(i, "clutch.master", *v, f64::MIN, f64::MAX)?;
        }
        let released = self.pressed && !pressed;
        self.pressed = pressed;
        let mut reindexed = false;
        self.phase = match self.phase {
            Phase::Startup if released && self.params.inside(&t) => {
                self.reindex(master);
                reindexed = true;
                Phase::Engaged
            }
            Phase::Startup => Phase::Startup,
            Phase::Engaged if pressed => {
                self.held = self.mapped(master);
                Phase::Clutched
            }
            Phase::Engaged => Phase::Engaged,
            Phase::Clutched if released => {
                self.reindex(master);
                reindexed = true;
                Phase::Engaged
            }
            Phase::Clutched => Phase::Clutched,
        };
        // On the release tick the reference is the held pose itself (the
        // re-indexed map gives it too, up to round-off).
        let reference = match self.phase {
            Phase::Engaged if !reindexed => self.mapped(master),
            _ => self.held,
        };
        Ok(ClutchOutput {
            reference,
            phase: self.phase,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
        Isometry3::translation(x, y, z)
    }

    #[test]
    fn teleoperation_starts_only_on_a_release_inside_the_workspace() {
        let slave = at(0.5, 0.0, 0.4);
        let mut c = Clutch::new(ClutchParams::default(), slave).unwrap();
        let rest = at(0.05, 0.0, 0.05); // power-on rest, outside the box
        let inside = at(0.25, 0.0, 0.23);
        // Not pressed at all, then pressed and released outside: still waiting.
        for pressed in [false, true, false] {
            let out = c.step(&rest, pressed).unwrap();
            assert_eq!(out.phase, Phase::Startup);
            assert_eq!(out.reference, slave);
        }
        // Press, carry it inside (the slave holds), release: engaged, no jump.
        assert_eq!(c.step(&rest, true).unwrap().reference, slave);
        assert_eq!(c.step(&inside, true).unwrap().reference, slave);
        let out = c.step(&inside, false).unwrap();
        assert_eq!(out.phase, Phase::Engaged);
        assert!((out.reference.translation.vector - slave.translation.vector).norm() < 1e-15);
        // Now the slave follows, scaled.
        let out = c.step(&at(0.26, 0.0, 0.23), false).unwrap();
        assert!((out.reference.translation.vector - Vector3::new(0.51, 0.0, 0.4)).norm() < 1e-12);
    }

    #[test]
    fn motion_is_scaled() {
        let params = ClutchParams {
            scale: 2.5,
            ..ClutchParams::default()
        };
        let mut c = Clutch::new(params, Isometry3::identity()).unwrap();
        c.step(&at(0.25, 0.0, 0.2), true).unwrap();
        c.step(&at(0.25, 0.0, 0.2), false).unwrap();
        let out = c.step(&at(0.27, -0.01, 0.2), false).unwrap();
        assert!(
            (out.reference.translation.vector - Vector3::new(0.05, -0.025, 0.0)).norm() < 1e-12
        );
    }

    #[test]
    fn bad_inputs_are_named() {
        let bad = ClutchParams {
            scale: 0.0,
            ..ClutchParams::default()
        };
        assert!(matches!(
            Clutch::new(bad, Isometry3::identity()),
            Err(ControlError::OutOfRange {
                name: "clutch.scale",
                ..
            })
        ));
        let mut c = Clutch::new(ClutchParams::default(), Isometry3::identity()).unwrap();
        let before = c;
        assert!(c.step(&at(f64::NAN, 0.0, 0.0), true).is_err());
        assert_eq!(c, before);
    }

    #[test]
    fn a_turn_of_the_master_about_the_vertical_turns_the_slave_about_the_vertical() {
        // Handle frame j8 down, tool frame z down: the map is in the base
        // frame, so the slave's tool keeps pointing down.
        let handle = Isometry3::from_parts(
            Translation3::new(0.25, 0.0, 0.2275),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -std::f64::consts::FRAC_PI_2),
        );
        let tool = Isometry3::from_parts(
            Translation3::new(0.45, 0.0, 0.25),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let mut c = Clutch::new(ClutchParams::default(), tool).unwrap();
        c.step(&handle, true).unwrap();
        c.step(&handle, false).unwrap();
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
        let turned = Isometry3::from_parts(handle.translation, yaw * handle.rotation);
        let out = c.step(&turned, false).unwrap();
        let down = out.reference.rotation * Vector3::z();
        assert!(
            (down - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12,
            "{down}"
        );
        let delta = out.reference.rotation * tool.rotation.inverse();
        assert!((delta.scaled_axis() - Vector3::new(0.0, 0.0, 0.3)).norm() < 1e-12);
    }

    proptest! {
        /// Random master motion and button presses: the slave reference holds
        /// while pressed (and before the start), and moves at most `s` times
        /// the master's step (and the master's rotation) on every tick, the
        /// releases included.
        #[test]
        fn the_slave_reference_never_jumps(
            steps in proptest::collection::vec(
                (proptest::array::uniform3(-1e-3f64..1e-3), proptest::array::uniform3(-1e-2f64..1e-2), 0u8..20),
                1..600,
            ),
            scale in 0.1f64..5.0,
        ) {
            let params = ClutchParams { scale, ..ClutchParams::default() };
            let slave0 = Isometry3::from_parts(
                Translation3::new(0.4, 0.1, 0.5),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.2, -0.1, 0.3)),
            );
            let mut c = Clutch::new(params, slave0).unwrap();
            let mut master = at(0.25, 0.0, 0.23);
            let mut pressed = false;
            let mut last = slave0;
            let mut engaged_once = false;
            let mut phase = Phase::Startup;
            for (dp, dr, toggle) in steps {
                let before = master;
                master = Isometry3::from_parts(
                    Translation3::from(master.translation.vector + Vector3::from(dp)),
                    UnitQuaternion::from_scaled_axis(Vector3::from(dr)) * master.rotation,
                );
                if toggle == 0 {
                    pressed = !pressed;
                }
                let out = c.step(&master, pressed).unwrap();
                let dt = (out.reference.translation.vector - last.translation.vector).norm();
                let dm = (master.translation.vector - before.translation.vector).norm();
                let angle = out.reference.rotation.angle_to(&last.rotation);
                let angle_m = master.rotation.angle_to(&before.rotation);
                prop_assert!(dt <= scale * dm + 1e-12, "jump {dt} for a master step {dm}");
                prop_assert!(angle <= angle_m + 1e-9, "rotation jump {angle} for {angle_m}");
                // Held through the clutched ticks and through the release.
                if phase == Phase::Clutched {
                    prop_assert_eq!(out.reference, last);
                }
                match out.phase {
                    Phase::Clutched => {}
                    Phase::Startup => {
                        prop_assert!(!engaged_once);
                        prop_assert_eq!(out.reference, slave0);
                    }
                    Phase::Engaged => engaged_once = true,
                }
                prop_assert_eq!(out.phase == Phase::Clutched, pressed && engaged_once);
                last = out.reference;
                phase = out.phase;
            }
        }
    }
}
