//! The master side of Cartesian teleoperation on the twin pantograph (001
//! §4.1-4.2, Figure 4.2's master half): encoders → forward kinematics with
//! the tip check (§3.2) → the filtered derivative `s/(τc s + 1)` of the
//! joint angles (`τc` = 25 ms on the master, §4.1.1) → the twist `ẋ = J q̇`
//! with `J` from the slow loop (200 Hz, [`SlowHold`]) → the down packet.
//! The wrench that comes back is reflected as `τ = Jᵀ F` (eq 3.40),
//! `F = k_f ∘ W − B ẋ`: the force-reflection gains per axis and a small
//! Cartesian damping on the handle. Nothing is reflected while the button
//! is pressed (the master moves freely) or the slave is not following.
//!
//! Any kinematic error (a reading that fails the tip check, a NaN, a singular
//! Jacobian) is returned as the named [`PantographError`]: the station puts
//! the device in its safe state, never a panic.

use super::packet::{DownPacket, UpPacket};
use super::scheme::{MasterScheme, SchemeParams};
use super::Twist;
use crate::error::{check_range, ControlError};
use crate::kinematics::multirate::{Rates, SlowHold};
use crate::kinematics::pantograph::jacobian::PantographJacobian;
use crate::kinematics::pantograph::{self, Joints, PantographError, PantographParams};
use crate::scheme::filter::FilteredDerivative;

/// Master-side parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderParams {
    /// The device's kinematics.
    pub geometry: PantographParams,
    /// Filtered-derivative time constant (s). Default 0.025 (001 §4.1.1).
    pub tau_c: f64,
    /// Loop rates (1 kHz fast, 200 Hz Jacobians by default).
    pub rates: Rates,
    /// Force-reflection gains on `[f; m]` (dimensionless). Default 0.02 on
    /// the force and 0 on the moment, both from the closed-loop test
    /// (`sim-plant/tests/cartesian_teleop.rs`): the handle with a relaxed
    /// hand is a light 5 Hz oscillator, and the SPO's estimate lags by tens
    /// of milliseconds; with 0.05 the writing contact bounced and grew, with
    /// 0.02 (and [`Self::damping`]) it holds, at 1 and 50 ms delay. The
    /// handle's orientation is held only by the weak grip and two wrist axes
    /// are passive, so a reflected moment estimate tilted it, the slave
    /// followed the tilt, and the loop diverged.
    pub force_gain: Twist,
    /// Cartesian damping on the handle (N·s/m on `v`, N·m·s/rad on `ω`).
    /// Default (20, 0.01): with the hand's 5 N·s/m, the handle-hand
    /// oscillator near critical damping (2 N·s/m let the contact bounce).
    pub damping: (f64, f64),
    /// Largest motor torque (N·m) per joint, as the drives deliver.
    pub torque_limit: Joints,
}

impl Default for LeaderParams {
    fn default() -> Self {
        Self {
            geometry: PantographParams::default(),
            tau_c: 0.025,
            rates: Rates::default(),
            force_gain: Twist::from([0.02, 0.02, 0.02, 0.0, 0.0, 0.0]),
            damping: (20.0, 0.01),
            torque_limit: Joints::from([0.235, 0.235, 0.235, 0.235, 0.235, 0.235, 0.1]),
        }
    }
}

/// One master tick's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderOutput {
    /// Motor torques (N·m), within the limits.
    pub torque: Joints,
    /// What to send to the slave.
    pub packet: DownPacket,
    /// The Cartesian force reflected on the handle (before the torque limits).
    pub reflected: Twist,
}

/// The master-side law.
#[derive(Debug, Clone)]
pub struct CartesianLeader {
    params: LeaderParams,
    derivative: FilteredDerivative<7>,
    jacobian: SlowHold<Result<PantographJacobian, PantographError>>,
    scheme: MasterScheme,
    tick: u64,
}

impl CartesianLeader {
    /// The law for `params`.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for a bad rate, time constant, gain or
    /// limit; a bad geometry is reported on the first tick.
    pub fn new(params: LeaderParams) -> Result<Self, ControlError> {
        check_range(usize::MAX, "leader.tau_c", params.tau_c, 0.0, 10.0)?;
        for i in 0..6 {
            check_range(i, "leader.force_gain", params.force_gain[i], 0.0, 100.0)?;
        }
        check_range(usize::MAX, "leader.damping", params.damping.0, 0.0, 1e4)?;
        check_range(usize::MAX, "leader.damping", params.damping.1, 0.0, 1e4)?;
        for i in 0..7 {
            check_range(i, "leader.torque_limit", params.torque_limit[i], 0.0, 1e3)?;
        }
        Ok(Self {
            derivative: FilteredDerivative::new(nalgebra::SVector::repeat(params.tau_c)),
            jacobian: SlowHold::new(&params.rates)?,
            scheme: MasterScheme::new(&SchemeParams::default())?,
            params,
            tick: 0,
        })
    }

    /// The same law under another scheme ([`super::scheme`]; default the
    /// TSMCSPO's, which reflects the slave's wrench). The follower must run
    /// the same one ([`super::follower::CartesianFollower::with_scheme`]).
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for a scheme gain out of range.
    pub fn with_scheme(mut self, scheme: &SchemeParams) -> Result<Self, ControlError> {
        self.scheme = MasterScheme::new(scheme)?;
        Ok(self)
    }

    /// Forget the derivative's history and the held Jacobian.
    pub fn reset(&mut self) {
        self.derivative.reset();
        self.jacobian.reset();
        self.scheme.reset();
    }

    /// One fast tick: the encoders `q` (rad), the button, the latest packet
    /// from the slave and the period `dt` (s).
    ///
    /// # Errors
    /// The [`PantographError`] of the forward kinematics or the Jacobian.
    pub fn step(
        &mut self,
        q: &Joints,
        button: bool,
        up: &UpPacket,
        dt: f64,
    ) -> Result<LeaderOutput, PantographError> {
        let p = &self.params;
        self.params.geometry.validate()?;
        let state = pantograph::forward(&p.geometry, q)?;
        let qdot = self.derivative.step(q, dt);
        let geometry = p.geometry;
        let jac = (*self
            .jacobian
            .tick(|| PantographJacobian::at_state(&geometry, &state)))?;
        let twist = jac.twist(&qdot);
        let channel = self
            .scheme
            .step(&twist, &up.wrench, &up.wave, up.engaged, !button, dt);
        let mut reflected = Twist::zeros();
        if up.engaged && !button {
            let (bv, bw) = p.damping;
            for i in 0..6 {
                let b = if i < 3 { bv } else { bw };
                reflected[i] = p.force_gain[i] * channel.channel[i] - b * twist[i];
            }
        }
        let raw = jac.torques(&reflected);
        let torque = Joints::from_fn(|i, _| raw[i].clamp(-p.torque_limit[i], p.torque_limit[i]));
        self.tick += 1;
        Ok(LeaderOutput {
            torque,
            packet: DownPacket {
                tick: self.tick,
                pose: state.pose,
                twist,
                button,
                wave: channel.wave,
            },
            reflected,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reading_that_fails_the_tip_check_is_an_error_not_a_torque() {
        let p = LeaderParams::default();
        let mut l = CartesianLeader::new(p).unwrap();
        let mut q = pantograph::inverse(&p.geometry, &p.geometry.home()).unwrap();
        let ok = l.step(&q, false, &UpPacket::idle(), 1e-3).unwrap();
        assert_eq!(ok.torque, Joints::zeros());
        q[0] += 0.5;
        assert!(matches!(
            l.step(&q, false, &UpPacket::idle(), 1e-3),
            Err(PantographError::TipDistance { .. })
        ));
        q[0] = f64::NAN;
        assert!(matches!(
            l.step(&q, false, &UpPacket::idle(), 1e-3),
            Err(PantographError::NotFinite { index: 0 })
        ));
    }

    #[test]
    fn the_wrench_is_reflected_through_jt_only_while_engaged() {
        let p = LeaderParams::default();
        let mut l = CartesianLeader::new(p).unwrap();
        let q = pantograph::inverse(&p.geometry, &p.geometry.home()).unwrap();
        let up = UpPacket {
            tick: 1,
            wrench: Twist::from([0.0, 0.0, 10.0, 0.0, 0.0, 0.0]),
            engaged: true,
            wave: Twist::zeros(),
        };
        let out = l.step(&q, false, &up, 1e-3).unwrap();
        assert!((out.reflected[2] - 0.2).abs() < 1e-12);
        let jac = PantographJacobian::at(&p.geometry, &q).unwrap();
        // At rest: τ = Jᵀ (k_f W), and Hᵀ τ gives back the force on the handle.
        assert!((jac.inverse.transpose() * out.torque - out.reflected).norm() < 1e-9);
        let pressed = l.step(&q, true, &up, 1e-3).unwrap();
        assert_eq!(pressed.torque, Joints::zeros());
        assert!(pressed.packet.button);
        let idle = l
            .step(
                &q,
                false,
                &UpPacket {
                    engaged: false,
                    ..up
                },
                1e-3,
            )
            .unwrap();
        assert_eq!(idle.torque, Joints::zeros());
    }
}
