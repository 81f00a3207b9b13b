//! The bilateral schemes of 001 in Cartesian form between the twin
//! pantograph and the CRS A465 (001 §4.2-4.4, Figures 4.2-4.6), one selector
//! for both sides ([`CartesianScheme`]):
//!
//! * [`CartesianScheme::TsmcspoImpedance`] (default): the per-joint TSMCSPO
//!   tracking the inverse-kinematics solution, the SPO's `−J^{−T} τ̂_e`
//!   reflected ([`super::slave`]; sensorless, both seeds joined);
//! * [`CartesianScheme::Kfb`] (eq 4.1, Figure 4.2): the joint PD of
//!   Table 4.1 towards the 8-solution inverse kinematics' selection, with the
//!   derivative `s/(τ_c s + 1)` of the measured angles (`τ_c` = 2 ms), and the
//!   wrist force/torque sensor's wrench reflected;
//! * [`CartesianScheme::Peb`] (eq 4.3, Figures 4.3-4.5): the PI on the
//!   Cartesian velocity error `F_s = K_i ∫(ẋ_sd − ẋ_s) + K_pi (ẋ_sd − ẋ_s)`,
//!   `ẋ_s = J q̇_s` with the filtered joint rates and the slow loop's `J`,
//!   `τ = Jᵀ F_s` through Table 4.3; the master renders `F_md = −F_s`.
//!   [`PebForm::PositionCorrected`] replaces the integral by the pose error
//!   the clutch's reference and the forward kinematics give (ERRATA 6 of 001:
//!   the drift removed);
//! * [`CartesianScheme::Wave`] (eqs 4.4-4.5, Figure 4.6, Table 4.4): six
//!   independent waves on `[v; ω]`, the slave's PI of eq 4.3 solved together
//!   with eq 4.5 ([`WaveSlave::step_affine`]); low-pass filters on the
//!   outgoing waves.
//!
//! Departures from 001, each because the simulated arm has weight and 001's
//! text does not say how its arm carried it: every scheme's slave torque adds
//! the nominal model's gravity `G_n(θ)` (the arm's own drives compensated
//! gravity on the real CRS A465; without it Table 4.1's `K_p = 143 N·m/rad`
//! sags the shoulder by a tenth of a radian). A motion scale `s ≠ 1` enters
//! the wave scheme as a power-preserving transformer (`ẋ_sd = s ẋ_wave`,
//! `F_wave = s F_s` on the translations), so the channel stays passive.

use super::Twist;
use crate::error::{check_range, ControlError};
use crate::kinematics::crs_a465::{self, Joints};
use crate::kinematics::multirate::CrsJacobian;
use crate::scheme::filter::FilteredDerivative;
use crate::scheme::kfb::{self, KfbSlave, CRS_VELOCITY_FILTER_S};
use crate::scheme::peb::{self, PebForm, VelocityPi};
use crate::scheme::wave::{self, WaveMaster, WaveSlave, WaveTransform};
use nalgebra::Isometry3;

mod tables;

/// Which scheme runs between master and slave.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CartesianScheme {
    /// Per-joint TSMCSPO on the inverse kinematics, the SPO's wrench
    /// estimate (or, with [`super::follower::WrenchSource::Sensor`], the
    /// sensor's) reflected.
    #[default]
    TsmcspoImpedance,
    /// Kinesthetic force based: joint PD on the inverse kinematics, the
    /// wrist force/torque sensor reflected (eq 4.1).
    Kfb,
    /// Position error based: the Cartesian velocity PI of eq 4.3.
    Peb(PebForm),
    /// Wave variables on the Cartesian velocity PI (eqs 4.4-4.5).
    Wave,
}

impl CartesianScheme {
    /// Every scheme, the default first.
    pub const ALL: [CartesianScheme; 5] = [
        CartesianScheme::TsmcspoImpedance,
        CartesianScheme::Kfb,
        CartesianScheme::Peb(PebForm::VelocityPi),
        CartesianScheme::Peb(PebForm::PositionCorrected),
        CartesianScheme::Wave,
    ];

    /// A short name for tables and reports.
    pub fn name(self) -> &'static str {
        match self {
            CartesianScheme::TsmcspoImpedance => "tsmcspo (sensorless)",
            CartesianScheme::Kfb => "kfb (F/T sensor)",
            CartesianScheme::Peb(PebForm::VelocityPi) => "peb (velocity PI)",
            CartesianScheme::Peb(PebForm::PositionCorrected) => "peb (pos-corrected)",
            CartesianScheme::Wave => "wave",
        }
    }
}

/// The scheme and its gains (both sides take the same value).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SchemeParams {
    /// The scheme.
    pub scheme: CartesianScheme,
    /// `K_i` of eq 4.3 per Cartesian DOF `[x, y, z, φ, θ, ψ]` (N/m, N·m/rad).
    /// Default: Table 4.2 in SI ([`peb::table4_2`]) for the translations,
    /// and 50 N·m/rad for the rotations (see [`Self::default`]).
    pub peb_ki: Twist,
    /// `K_pi` of eq 4.3 (N·s/m, N·m·s/rad).
    pub peb_kpi: Twist,
    /// Wave impedance `b` per DOF (N·s/m, N·m·s/rad).
    pub wave_impedance: Twist,
    /// Cut-off of the master's outgoing-wave filter (rad/s; `∞` none).
    pub master_cutoff: Twist,
    /// Cut-off of the slave's outgoing-wave filter (rad/s; `∞` none).
    pub slave_cutoff: Twist,
    /// Joint PD of eq 4.1: `K_p` (N·m/rad). Default Table 4.1.
    pub kfb_kp: Joints,
    /// `K_d` (N·m·s/rad). Default Table 4.1.
    pub kfb_kd: Joints,
    /// Time constant of the slave's filtered derivative (s). Default 2 ms
    /// (001 §4.3).
    pub slave_tau_c: f64,
}

impl Default for SchemeParams {
    /// Tables 4.1, 4.2 and 4.4 of 001 in SI, except the rotational gains:
    /// Table 4.2's `K_pi` of 100-200 N·m·s/rad on the wrist (reflected rotor
    /// inertia 0.2 kg·m² per joint) puts `K_pi dt / J` near 1 at 1 kHz, at
    /// the edge of the discrete loop's stability, and its `K_i` of
    /// 2500-5000 N·m/rad asks for more than the wrist's 20-30 N·m for a
    /// degree of error. 50 N·m/rad and 2 N·m·s/rad hold the tool's
    /// orientation to a fraction of a degree in the closed-loop test; Table
    /// 4.4's rotational `b = 2000` is lowered to 2 N·m·s/rad with them (the
    /// wave impedance sets the damping the slave's desired rate sees, and
    /// 2000 would freeze the wrist). [`Self::tables`] has them as printed.
    fn default() -> Self {
        let (ki, kpi) = peb::table4_2();
        let (b, master, slave) = wave::table4_4();
        let (kp, kd) = kfb::table4_1();
        let rot = |v: Twist, r: f64| Twist::from([v[0], v[1], v[2], r, r, r]);
        Self {
            scheme: CartesianScheme::TsmcspoImpedance,
            peb_ki: rot(ki, 50.0),
            peb_kpi: rot(kpi, 2.0),
            wave_impedance: rot(b, 2.0),
            master_cutoff: master,
            slave_cutoff: slave,
            kfb_kp: kp,
            kfb_kd: kd,
            slave_tau_c: CRS_VELOCITY_FILTER_S,
        }
    }
}

impl SchemeParams {
    /// These gains with another scheme.
    pub fn with(scheme: CartesianScheme) -> Self {
        Self {
            scheme,
            ..Self::default()
        }
    }

    /// Check ranges.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] naming the first gain out of range.
    pub fn validate(&self) -> Result<(), ControlError> {
        for i in 0..6 {
            check_range(i, "scheme.peb_ki", self.peb_ki[i], 0.0, 1e7)?;
            check_range(i, "scheme.peb_kpi", self.peb_kpi[i], 0.0, 1e6)?;
            check_range(
                i,
                "scheme.wave_impedance",
                self.wave_impedance[i],
                1e-9,
                1e7,
            )?;
            check_range(i, "scheme.kfb_kp", self.kfb_kp[i], 0.0, 1e6)?;
            check_range(i, "scheme.kfb_kd", self.kfb_kd[i], 0.0, 1e5)?;
            for (name, c) in [
                ("scheme.master_cutoff", self.master_cutoff[i]),
                ("scheme.slave_cutoff", self.slave_cutoff[i]),
            ] {
                if c.is_nan() || c <= 0.0 {
                    return Err(ControlError::OutOfRange {
                        joint: i,
                        name,
                        value: c,
                        min: f64::MIN_POSITIVE,
                        max: f64::INFINITY,
                    });
                }
            }
        }
        check_range(usize::MAX, "scheme.slave_tau_c", self.slave_tau_c, 0.0, 1.0)?;
        Ok(())
    }

    fn transform(&self) -> Result<WaveTransform<6>, ControlError> {
        WaveTransform::impedance(&self.wave_impedance)
    }
}

/// The pose error `[p_d − p; log(R_d Rᵀ)]` (m, rad; base frame).
pub fn pose_error(desired: &Isometry3<f64>, actual: &Isometry3<f64>) -> Twist {
    let dp = desired.translation.vector - actual.translation.vector;
    let dr = (desired.rotation * actual.rotation.inverse()).scaled_axis();
    Twist::from([dp.x, dp.y, dp.z, dr.x, dr.y, dr.z])
}

/// What the slave side of a scheme needs in one tick.
#[derive(Debug, Clone, Copy)]
pub struct SlaveInput<'a> {
    /// Encoder angles (rad).
    pub theta: &'a Joints,
    /// The slow loop's Jacobians at (about) `theta`.
    pub jacobian: &'a CrsJacobian,
    /// The clutch's Cartesian reference (slave base frame).
    pub reference: &'a Isometry3<f64>,
    /// The master's twist as the slave's desired twist (translation already
    /// scaled), zero unless engaged.
    pub desired_twist: &'a Twist,
    /// The selected inverse-kinematics solution (KFB).
    pub joint_reference: &'a Joints,
    /// The wave received from the master, `v_s = u_m(t − T)`.
    pub wave: &'a Twist,
    /// Whether the slave follows the master (clutch engaged).
    pub engaged: bool,
    /// The clutch's translation scale.
    pub scale: f64,
    /// Nominal gravity torque `G_n(θ)` (N·m).
    pub gravity: &'a Joints,
    /// Period (s).
    pub dt: f64,
}

/// One slave tick of a scheme.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlaveOutput {
    /// Joint torques before Table 4.3 (N·m), gravity included.
    pub torque: Joints,
    /// Filtered joint rates (rad/s).
    pub velocity: Joints,
    /// The slave's Cartesian force `F_s` (PEB, wave; zero for KFB).
    pub force: Twist,
    /// The position error as the controller sees it (PEB, wave: the
    /// integral of the velocity error, or the pose error), m and rad.
    pub controller_error: Twist,
    /// Outgoing wave `u_s` (zero unless the wave scheme is engaged).
    pub wave: Twist,
}

/// The slave side of the schemes other than the TSMCSPO.
#[derive(Debug, Clone)]
pub struct SlaveScheme {
    params: SchemeParams,
    derivative: FilteredDerivative<6>,
    pi: VelocityPi<6>,
    wave: WaveSlave<6>,
    kfb: KfbSlave<6>,
    was_engaged: bool,
}

impl SlaveScheme {
    /// The slave side for `params`.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for a gain out of range.
    pub fn new(params: SchemeParams) -> Result<Self, ControlError> {
        params.validate()?;
        let form = match params.scheme {
            CartesianScheme::Peb(form) => form,
            _ => PebForm::VelocityPi,
        };
        let tau = Joints::repeat(params.slave_tau_c);
        Ok(Self {
            derivative: FilteredDerivative::new(tau),
            pi: VelocityPi::new(params.peb_ki, params.peb_kpi, form),
            wave: WaveSlave::new(params.transform()?, params.slave_cutoff),
            kfb: KfbSlave::new(params.kfb_kp, params.kfb_kd, tau),
            params,
            was_engaged: false,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &SchemeParams {
        &self.params
    }

    /// Forget filters and integrals (after a fault).
    pub fn reset(&mut self) {
        self.derivative.reset();
        self.pi.reset();
        self.wave.reset();
        self.kfb.reset();
        self.was_engaged = false;
    }

    /// One tick.
    pub fn step(&mut self, input: &SlaveInput<'_>) -> SlaveOutput {
        let dt = input.dt;
        let j = &input.jacobian.jacobian;
        let mut out = SlaveOutput {
            torque: Joints::zeros(),
            velocity: Joints::zeros(),
            force: Twist::zeros(),
            controller_error: Twist::zeros(),
            wave: Twist::zeros(),
        };
        if self.params.scheme == CartesianScheme::Kfb {
            out.torque = self.kfb.step(input.joint_reference, input.theta, dt) + input.gravity;
            out.velocity = self.kfb.velocity();
            return out;
        }
        let qdot = self.derivative.step(input.theta, dt);
        let xdot = j * qdot;
        let wave_on = self.params.scheme == CartesianScheme::Wave && input.engaged;
        if wave_on && !self.was_engaged {
            self.wave.reset();
        }
        self.was_engaged = input.engaged;
        let force = if wave_on {
            // The scale as a transformer: ẋ_sd = k ẋ_w, F_w = k F_s.
            let k = Twist::from([input.scale, input.scale, input.scale, 1.0, 1.0, 1.0]);
            let (gain, offset) = self.pi.affine(&xdot, dt);
            let s = self.wave.step_affine(
                &k.component_mul(&k).component_mul(&gain),
                &k.component_mul(&offset),
                input.wave,
                dt,
            );
            let desired = k.component_mul(&s.velocity);
            self.pi.commit(&desired, &xdot, dt);
            out.wave = s.wave;
            s.force.component_div(&k)
        } else {
            let pose = crs_a465::chain().forward(input.theta);
            let error = pose_error(input.reference, &pose);
            let desired = if self.params.scheme == CartesianScheme::Wave {
                Twist::zeros()
            } else {
                *input.desired_twist
            };
            self.pi
                .step((&error, &desired), (&Twist::zeros(), &xdot), dt)
        };
        out.controller_error = self.pi.position_error();
        out.torque = j.transpose() * force + input.gravity;
        out.velocity = qdot;
        out.force = force;
        out
    }
}

/// The master side of the schemes: the Cartesian force the channel asks the
/// handle to render, before the leader's force-reflection gains.
#[derive(Debug, Clone)]
pub struct MasterScheme {
    scheme: CartesianScheme,
    wave: WaveMaster<6>,
    was_active: bool,
}

/// One master tick of a scheme.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MasterOutput {
    /// Cartesian force on the handle (N, N·m, master base frame), before
    /// the force-reflection gains.
    pub channel: Twist,
    /// Outgoing wave `u_m` (zero except under the wave scheme).
    pub wave: Twist,
}

impl MasterScheme {
    /// The master side for `params`.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for a gain out of range.
    pub fn new(params: &SchemeParams) -> Result<Self, ControlError> {
        params.validate()?;
        Ok(Self {
            scheme: params.scheme,
            wave: WaveMaster::new(params.transform()?, params.master_cutoff),
            was_active: false,
        })
    }

    /// The scheme.
    pub fn scheme(&self) -> CartesianScheme {
        self.scheme
    }

    /// Forget the wave filter.
    pub fn reset(&mut self) {
        self.wave.reset();
        self.was_active = false;
    }

    /// One tick: the handle's twist, the slave's latest wrench (the
    /// environment's on the tool, estimated or sensed; `−F_s` under PEB) and
    /// wave, whether the slave follows (`engaged`), and whether the button
    /// is up. The waves run while the button is up (so the slave's first
    /// engaged tick already receives the master's motion); the force is
    /// rendered only while the slave follows.
    pub fn step(
        &mut self,
        twist: &Twist,
        wrench: &Twist,
        incoming_wave: &Twist,
        engaged: bool,
        button_up: bool,
        dt: f64,
    ) -> MasterOutput {
        let mut out = MasterOutput {
            channel: Twist::zeros(),
            wave: Twist::zeros(),
        };
        if self.scheme == CartesianScheme::Wave {
            if button_up && !self.was_active {
                self.wave.reset();
            }
            self.was_active = button_up;
            if button_up {
                let m = self.wave.step(twist, incoming_wave, dt);
                out.wave = m.wave;
                if engaged {
                    out.channel = -m.force;
                }
            }
        } else if engaged && button_up {
            out.channel = *wrench;
        }
        out
    }
}

#[cfg(test)]
mod tests;
