//! The slave side of Cartesian teleoperation on the CRS A465 (001 Figures
//! 4.2 and 4.5, the slave half): the master's pose and button → the clutch
//! with its motion scale ([`Clutch`], §5.6(3)) → the 8-solution inverse
//! kinematics with the least-motion selection (§2.4, §4.2.1; no feasible
//! solution means no motion: the reference holds) → per-joint TSMCSPO
//! ([`CrsTsmcspo`]) with the reference rates `q̇_d = J⁻¹ ẋ_d` through the
//! damped inverse of the slow loop (200 Hz) → the joint-limit torque safety
//! of Table 4.3 → the drives. The wrench sent back is the SPO's estimate
//! `−J^{−T} τ̂_e`, or a force sensor's reading for the KFB comparison.
//!
//! Under another scheme ([`CartesianFollower::with_scheme`]: KFB, PEB, wave
//! variables, [`super::scheme`]) the same clutch, inverse kinematics, slow
//! loop and Table 4.3 safety run; the torque is the scheme's, and the SPO
//! still observes beside it so that its estimate can be compared.
//!
//! Frames: the clutch applies the master's motion since the release in the
//! shared base frame (`p_s = p_0 + s p_m`, `R_s = R_m R_0`), so the reference
//! twist is `[s v_m; ω_m]` and the wrench goes back as it is, `[f; m]` (the
//! same power pairing, up to the scale on the force).

use super::packet::{DownPacket, UpPacket};
use super::scheme::{CartesianScheme, SchemeParams, SlaveInput, SlaveOutput, SlaveScheme};
use super::slave::{CrsOutput, CrsTsmcspo, IkTracker, JointReference};
use super::Twist;
use crate::clutch::{Clutch, ClutchParams, Phase};
use crate::error::{check_range, ControlError};
use crate::kinematics::crs_a465::{self, Joints};
use crate::kinematics::dls::Damping;
use crate::kinematics::limit_safety::{Guard, LimitSafety};
use crate::kinematics::multirate::{CrsJacobian, Rates, SlowHold};
use nalgebra::{Isometry3, Vector3};

/// What the slave reflects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WrenchSource {
    /// The SPO's sensorless estimate (issue 10: both seeds joined).
    Estimate,
    /// A force/torque sensor at the tool (001's KFB).
    Sensor,
}

/// How the SPO's joint torques `τ̂_e` become the reflected estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ContactModel {
    /// The full wrench, `Ŵ = −J^{−T} τ̂_e` (damped): six torques, six
    /// unknowns.
    #[default]
    Wrench,
    /// A force at the tool point with no moment there (a tool tip touching
    /// its environment), fitted by least squares to all six torques
    /// ([`CrsJacobian::point_force`]); the moment sent is zero. In the
    /// bilateral writing test (`sim-plant/tests/cartesian_teleop.rs`),
    /// together with the TSMC's boundary layer on `ŝ` at 2 rad/s instead of
    /// 0.2, the estimate's RMSE went from 15.0 % / 16.1 % of the peak force
    /// (1 ms / 50 ms delay) to 9.4 % / 12.3 %.
    PointForce,
}

/// Slave-side parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerParams {
    /// The clutch, its start-up workspace and the motion scale.
    pub clutch: ClutchParams,
    /// Loop rates.
    pub rates: Rates,
    /// Damping of `J⁻¹` and `J^{−T}` near singularities.
    pub damping: Damping,
    /// Table 4.3's limits and holding gains.
    pub safety: LimitSafety<6>,
    /// What is sent back.
    pub source: WrenchSource,
    /// How the SPO's `τ̂_e` becomes the estimate sent back.
    pub contact: ContactModel,
}

impl Default for FollowerParams {
    fn default() -> Self {
        Self {
            clutch: ClutchParams::default(),
            rates: Rates::default(),
            damping: Damping {
                threshold: 0.02,
                max: 0.05,
            },
            safety: crate::kinematics::limit_safety::crs_a465(),
            source: WrenchSource::Estimate,
            contact: ContactModel::Wrench,
        }
    }
}

/// One slave tick's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerOutput {
    /// Joint torques for the drives (N·m).
    pub torque: Joints,
    /// What to send to the master.
    pub packet: UpPacket,
    /// The Cartesian reference after the clutch (slave base frame).
    pub reference: Isometry3<f64>,
    /// The joint reference the law tracked.
    pub joint_reference: JointReference,
    /// The clutch's phase.
    pub phase: Phase,
    /// No feasible inverse-kinematics solution this tick: the reference held.
    pub no_solution: bool,
    /// Table 4.3's action per joint.
    pub guard: [Guard; 6],
    /// The TSMCSPO tick (torque before the safety, `τ̂_e`, the wrench
    /// estimate). Under another scheme the SPO still observes (its estimate
    /// is there for comparison), and `torque` is the scheme's.
    pub law: CrsOutput,
    /// The scheme's tick under PEB, wave or KFB (`None` under the TSMCSPO).
    pub scheme: Option<SlaveOutput>,
}

/// The slave-side law.
#[derive(Debug, Clone)]
pub struct CartesianFollower {
    params: FollowerParams,
    clutch: Clutch,
    ik: IkTracker,
    law: CrsTsmcspo,
    jacobian: SlowHold<CrsJacobian>,
    scheme: Option<SlaveScheme>,
    /// Time constant of the joint reference's low-pass (s), 0 for none.
    reference_tau: f64,
    /// The low-passed joint reference (rad).
    filtered: Option<Joints>,
    tick: u64,
}

/// Default time constant of the low-pass on the joint reference (s): none.
/// The master's encoder steps (2000 counts per turn, 0.6 mm at the handle)
/// reach the slave's reference as steps; on the 5·10⁴ N/m table they are
/// ±5 N of contact force at 10-25 Hz that the SPO's estimate cannot follow.
/// A low-pass of the master's `τ_c` (25 ms, which gives the position
/// reference the lag the rate reference `J⁻¹ ẋ_m` already has) took the
/// bilateral test's estimate RMSE from 15.0 % to 14.0 % of the peak force,
/// and the free-motion tool error against the unfiltered master from 0.9 to
/// 4.8 mm: offered ([`CartesianFollower::with_reference_filter`]), not the
/// default.
pub const REFERENCE_TIME_CONSTANT: f64 = 0.0;

impl CartesianFollower {
    /// The law starting with the arm at `q0` (rad): the clutch holds its pose
    /// until the operator's first release inside the workspace.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for bad clutch parameters or rates.
    pub fn new(params: FollowerParams, law: CrsTsmcspo, q0: &Joints) -> Result<Self, ControlError> {
        Ok(Self {
            clutch: Clutch::new(params.clutch, crs_a465::chain().forward(q0))?,
            ik: IkTracker::new(*q0),
            law,
            jacobian: SlowHold::new(&params.rates)?,
            scheme: None,
            reference_tau: REFERENCE_TIME_CONSTANT,
            filtered: None,
            params,
            tick: 0,
        })
    }

    /// The same law with another time constant (s, 0 = none) of the
    /// low-pass on the joint reference ([`REFERENCE_TIME_CONSTANT`]).
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] (`follower.reference_tau`) outside 0..=1 s.
    pub fn with_reference_filter(mut self, tau: f64) -> Result<Self, ControlError> {
        self.reference_tau = check_range(usize::MAX, "follower.reference_tau", tau, 0.0, 1.0)?;
        Ok(self)
    }

    /// The same law under another scheme ([`super::scheme`]; default
    /// [`CartesianScheme::TsmcspoImpedance`]). The leader must run the same
    /// one ([`super::leader::CartesianLeader::with_scheme`]). Under
    /// [`CartesianScheme::Kfb`] every tick needs the sensor's wrench.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for a scheme gain out of range.
    pub fn with_scheme(mut self, scheme: &SchemeParams) -> Result<Self, ControlError> {
        self.scheme = match scheme.scheme {
            CartesianScheme::TsmcspoImpedance => {
                scheme.validate()?;
                None
            }
            _ => Some(SlaveScheme::new(*scheme)?),
        };
        Ok(self)
    }

    /// The same law reflecting the SPO's estimate under another contact
    /// model (default [`FollowerParams::contact`]).
    pub fn with_contact_model(mut self, contact: ContactModel) -> Self {
        self.params.contact = contact;
        self
    }

    /// The scheme in use.
    pub fn scheme(&self) -> CartesianScheme {
        self.scheme
            .as_ref()
            .map_or(CartesianScheme::TsmcspoImpedance, |s| s.params().scheme)
    }

    /// The clutch's phase.
    pub fn phase(&self) -> Phase {
        self.clutch.phase()
    }

    /// One fast tick: encoder angles `theta` (rad), the latest master packet,
    /// the torque the drives applied last tick (N·m), a force sensor's
    /// wrench on the tool if there is one (used with
    /// [`WrenchSource::Sensor`]), and the period `dt` (s).
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for a non-finite master pose, and
    /// (`kfb.sensor`) for a missing sensor wrench under KFB.
    pub fn step(
        &mut self,
        theta: &Joints,
        down: &DownPacket,
        applied: &Joints,
        sensor: Option<&Twist>,
        dt: f64,
    ) -> Result<FollowerOutput, ControlError> {
        if self.scheme() == CartesianScheme::Kfb && sensor.is_none() {
            return Err(ControlError::OutOfRange {
                joint: usize::MAX,
                name: "kfb.sensor (no wrench reading this tick)",
                value: f64::NAN,
                min: f64::MIN,
                max: f64::MAX,
            });
        }
        let damping = self.params.damping;
        let jac = *self.jacobian.tick(|| CrsJacobian::at(theta, &damping));
        let clutch = self.clutch.step(&down.pose, down.button)?;
        let engaged = clutch.phase == Phase::Engaged;
        let solved = self.ik.solve(&clutch.reference);
        let selected = solved.unwrap_or_else(|| self.ik.previous());
        // The first-order low-pass of the selected solution, exact for a
        // held input (`a = 1 − e^{−dt/τ}`).
        let a = if self.reference_tau > 0.0 {
            -(-dt / self.reference_tau).exp_m1()
        } else {
            1.0
        };
        let position = match self.filtered {
            Some(f) if a.is_finite() => f + (selected - f) * a,
            _ => selected,
        };
        if position.iter().all(|x| x.is_finite()) {
            self.filtered = Some(position);
        }
        let velocity = if engaged && solved.is_some() {
            let v = Vector3::new(down.twist[0], down.twist[1], down.twist[2])
                * self.params.clutch.scale;
            let xd = Twist::from([v.x, v.y, v.z, down.twist[3], down.twist[4], down.twist[5]]);
            let qd = jac.joint_rates(&xd);
            if qd.iter().all(|x| x.is_finite()) {
                qd
            } else {
                Joints::zeros()
            }
        } else {
            Joints::zeros()
        };
        let reference = JointReference { position, velocity };
        let (law, scheme) = match self.scheme.as_mut() {
            None => (self.law.step(theta, &reference, applied, &jac, dt), None),
            Some(scheme) => {
                let gravity = self.law.nominal().rigid.gravity_torque(theta);
                let desired = if engaged {
                    let s = self.params.clutch.scale;
                    Twist::from_fn(|i, _| {
                        if i < 3 {
                            s * down.twist[i]
                        } else {
                            down.twist[i]
                        }
                    })
                } else {
                    Twist::zeros()
                };
                let out = scheme.step(&SlaveInput {
                    theta,
                    jacobian: &jac,
                    reference: &clutch.reference,
                    desired_twist: &desired,
                    joint_reference: &position,
                    wave: &down.wave,
                    engaged,
                    scale: self.params.clutch.scale,
                    gravity: &gravity,
                    dt,
                });
                let mut law = self.law.observe(theta, applied, &jac, &out.torque, dt);
                law.velocity = out.velocity;
                (law, Some(out))
            }
        };
        let (torque, guard) = self.params.safety.apply(&law.torque, theta, &law.velocity);
        let kfb = self.scheme() == CartesianScheme::Kfb;
        let measured = match (scheme, sensor) {
            (Some(s), _) if !kfb => -s.force,
            (_, Some(w)) if kfb || self.params.source == WrenchSource::Sensor => *w,
            _ => match self.params.contact {
                ContactModel::Wrench => law.wrench,
                ContactModel::PointForce => {
                    let f = jac.point_force(&(-law.reaction_torque), &damping);
                    Twist::from([f.x, f.y, f.z, 0.0, 0.0, 0.0])
                }
            },
        };
        let wrench = if engaged { measured } else { Twist::zeros() };
        let wave = match scheme {
            Some(s) if engaged => s.wave,
            _ => Twist::zeros(),
        };
        self.tick += 1;
        Ok(FollowerOutput {
            torque,
            packet: UpPacket {
                tick: self.tick,
                wrench,
                engaged,
                wave,
            },
            reference: clutch.reference,
            joint_reference: reference,
            phase: clutch.phase,
            no_solution: solved.is_none(),
            guard,
            law,
            scheme,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cartesian::slave::{tests::nominal, CrsGains};
    use crate::kinematics::pantograph::PantographParams;
    use nalgebra::Translation3;

    const DT: f64 = 1e-3;

    fn q0() -> Joints {
        Joints::from([0.0, 0.4, 0.6, 0.0, 0.8, 0.0])
    }

    fn follower() -> CartesianFollower {
        let law = CrsTsmcspo::new(nominal(), CrsGains::standard(DT).unwrap(), &q0(), DT).unwrap();
        CartesianFollower::new(FollowerParams::default(), law, &q0()).unwrap()
    }

    fn packet(pose: Isometry3<f64>, button: bool) -> DownPacket {
        DownPacket {
            tick: 0,
            pose,
            twist: Twist::zeros(),
            button,
            wave: Twist::zeros(),
        }
    }

    #[test]
    fn the_slave_holds_until_the_first_release_then_an_unreachable_target_means_no_motion() {
        let mut f = follower();
        let home = PantographParams::default().home();
        let moved = Isometry3::from_parts(
            Translation3::from(home.translation.vector + Vector3::new(0.05, 0.0, 0.0)),
            home.rotation,
        );
        // Start-up: the master moves, no release yet: the reference is q0.
        let out = f
            .step(&q0(), &packet(moved, false), &Joints::zeros(), None, DT)
            .unwrap();
        assert_eq!(out.phase, Phase::Startup);
        assert!((out.joint_reference.position - q0()).norm() < 1e-9);
        assert_eq!(out.packet.wrench, Twist::zeros());
        assert!(!out.packet.engaged);
        // Press and release inside the workspace: engaged, still at q0.
        f.step(&q0(), &packet(home, true), &Joints::zeros(), None, DT)
            .unwrap();
        let out = f
            .step(&q0(), &packet(home, false), &Joints::zeros(), None, DT)
            .unwrap();
        assert_eq!(out.phase, Phase::Engaged);
        assert!((out.joint_reference.position - q0()).norm() < 1e-9);
        // Two metres away: no feasible solution, the reference holds.
        let far = Isometry3::from_parts(
            Translation3::from(home.translation.vector + Vector3::new(2.0, 0.0, 0.0)),
            home.rotation,
        );
        let out = f
            .step(&q0(), &packet(far, false), &Joints::zeros(), None, DT)
            .unwrap();
        assert!(out.no_solution);
        assert!((out.joint_reference.position - q0()).norm() < 1e-9);
        assert_eq!(out.joint_reference.velocity, Joints::zeros());
    }

    #[test]
    fn a_sensor_wrench_goes_up_as_it_is_while_engaged() {
        let params = FollowerParams {
            source: WrenchSource::Sensor,
            ..FollowerParams::default()
        };
        let law = CrsTsmcspo::new(nominal(), CrsGains::standard(DT).unwrap(), &q0(), DT).unwrap();
        let mut f = CartesianFollower::new(params, law, &q0()).unwrap();
        let home = PantographParams::default().home();
        let sensed = Twist::from([1.0, 2.0, 3.0, 0.1, 0.2, 0.3]);
        for button in [true, false] {
            f.step(
                &q0(),
                &packet(home, button),
                &Joints::zeros(),
                Some(&sensed),
                DT,
            )
            .unwrap();
        }
        let out = f
            .step(
                &q0(),
                &packet(home, false),
                &Joints::zeros(),
                Some(&sensed),
                DT,
            )
            .unwrap();
        assert!(out.packet.engaged);
        assert_eq!(out.packet.wrench, sensed);
    }

    #[test]
    fn kfb_without_a_sensor_reading_is_an_error_not_a_torque() {
        use crate::cartesian::scheme::{CartesianScheme, SchemeParams};
        let mut f = follower()
            .with_scheme(&SchemeParams::with(CartesianScheme::Kfb))
            .unwrap();
        assert_eq!(f.scheme(), CartesianScheme::Kfb);
        let home = PantographParams::default().home();
        let e = f
            .step(&q0(), &packet(home, false), &Joints::zeros(), None, DT)
            .unwrap_err();
        assert!(
            matches!(e, ControlError::OutOfRange { name, .. } if name.starts_with("kfb.sensor")),
            "{e}"
        );
        let sensed = Twist::from([0.0, 0.0, 4.0, 0.0, 0.0, 0.0]);
        for button in [true, false, false] {
            let out = f
                .step(
                    &q0(),
                    &packet(home, button),
                    &Joints::zeros(),
                    Some(&sensed),
                    DT,
                )
                .unwrap();
            if !button && out.packet.engaged {
                assert_eq!(out.packet.wrench, sensed);
                // Held at the start joints: eq 4.1 gives gravity alone.
                let g = f.law.nominal().rigid.gravity_torque(&q0());
                assert!((out.law.torque - g).norm() < 1e-6, "{}", out.law.torque - g);
            }
        }
    }
}
