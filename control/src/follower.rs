//! TSMCSPO follower tracking the leader (eqs 39-44 of 000, ERRATA 6-8).

use crate::error::{check_range, ControlError};
use crate::impedance::{ImpedanceFeedforward, TargetImpedance, LEADER_RATE_TIME_CONSTANT};
use crate::law::{ControllerKind, EstimatorKind, PdGains};
use crate::reaction::reaction_torque;
use crate::spo::{Spo, SpoEstimate, SpoGains};
use crate::tsmc::{Reference, Tsmc, TsmcGains};
use crate::JointVector;

mod friction;
pub use friction::{FrictionCompensation, FRICTION_VELOCITY_TIME_CONSTANT};

/// Nominal joint model of eqs 2-4 (`J θ̈ + D θ̇ + gravity + τ_e = T`, ERRATA 1)
/// that the follower's actuator mapping inverts, and the torque it may command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerModel<const N: usize> {
    /// Nominal joint inertia `J_n` at the start pose (kg·m²), > 0; the
    /// controller uses the pose's own `J_n(θ)` each tick, this value is
    /// for reports of `J_n ψ̂`.
    pub inertia: JointVector<N>,
    /// Nominal viscous damping `D_n` (N·m·s/rad), ≥ 0.
    pub damping: JointVector<N>,
    /// Largest joint torque the controller may command (N·m), > 0.
    pub torque_limit: JointVector<N>,
}

impl<const N: usize> FollowerModel<N> {
    /// Check ranges.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for the first parameter out of range.
    pub fn validate(&self) -> Result<(), ControlError> {
        for j in 0..N {
            check_range(j, "inertia", self.inertia[j], 1e-6, 1e5)?;
            check_range(j, "damping", self.damping[j], 0.0, 1e6)?;
            check_range(j, "torque_limit", self.torque_limit[j], 1e-6, 1e6)?;
        }
        Ok(())
    }
}

/// What the follower receives from the leader each tick (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderState<const N: usize> {
    /// Leader position `x_m` (rad).
    pub position: JointVector<N>,
    /// Leader velocity estimate `ẋ_m` (rad/s).
    pub velocity: JointVector<N>,
    /// Leader's estimated operator torque `τ̂_h` (N·m).
    pub operator_torque: JointVector<N>,
}

/// Output of one follower tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerOutput<const N: usize> {
    /// Joint torque to realise (N·m), within the torque limit.
    pub torque: JointVector<N>,
    /// Estimated reaction torque `τ̂_e` (N·m).
    pub reaction_torque: JointVector<N>,
    /// Observer estimates at this tick.
    pub estimate: SpoEstimate<N>,
    /// Estimated sliding variable `ŝ` (rad/s); zero under the PD baseline.
    pub sliding: JointVector<N>,
    /// Whether any joint's command was clamped.
    pub saturated: bool,
}

/// The follower's law and estimator choice ([`crate::law`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawChoice<const N: usize> {
    /// Tracking law.
    pub controller: ControllerKind,
    /// Reaction-torque estimate reflected to the leader and fed forward.
    pub estimator: EstimatorKind,
    /// Gains of the PD baseline (used only when `controller` is `Pd`).
    pub pd: PdGains<N>,
}

/// TSMCSPO follower: SPO + TSMC + target-impedance feed-forward + actuator
/// mapping; or one of the baselines of [`crate::law`] on the same SPO.
#[derive(Debug, Clone)]
pub struct FollowerController<const N: usize> {
    model: FollowerModel<N>,
    impedance: TargetImpedance<N>,
    feedforward: ImpedanceFeedforward,
    spo: Spo<N>,
    /// The estimation observer: the same eqs 15-18, fed with the torque the
    /// actuators measure they deliver instead of the torque requested of them
    /// (see [`FollowerController::step`]).
    estimation: Spo<N>,
    tsmc: Tsmc<N>,
    law: LawChoice<N>,
    /// `ẋ_m` of the previous tick, for the leader-rate feed-forward (rad/s).
    last_leader_velocity: Option<JointVector<N>>,
    /// Filtered rate of `ẋ_m` (rad/s²).
    leader_acceleration: JointVector<N>,
    /// In a controlled stop: the reference is a pose at rest.
    holding: bool,
    /// `ū` applied since the last tick, to the law's observer and to the
    /// estimation observer; they are advanced with it at the next tick,
    /// once the time between the two is known.
    pending: Option<(JointVector<N>, JointVector<N>)>,
    /// Friction the model knows.
    friction: FrictionCompensation<N>,
    /// Low-passed velocity of the estimation observer (rad/s), the
    /// friction's direction ([`FRICTION_VELOCITY_TIME_CONSTANT`]).
    friction_velocity: JointVector<N>,
    /// Dahl state `z ∈ [−1, 1]` of each joint with a friction memory
    /// ([`FrictionCompensation::memory_state`]).
    friction_state: JointVector<N>,
}

impl<const N: usize> FollowerController<N> {
    /// Build the controller for control period `dt` (s).
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] if a parameter is out of range.
    pub fn new(
        model: FollowerModel<N>,
        impedance: TargetImpedance<N>,
        feedforward: ImpedanceFeedforward,
        spo: SpoGains<N>,
        tsmc: TsmcGains<N>,
        dt: f64,
    ) -> Result<Self, ControlError> {
        model.validate()?;
        impedance.validate()?;
        let tsmc = Tsmc::new(tsmc, &spo, dt)?;
        Ok(Self {
            model,
            impedance,
            feedforward,
            spo: Spo::new(spo),
            estimation: Spo::new(spo),
            tsmc,
            law: LawChoice {
                controller: ControllerKind::Tsmcspo,
                estimator: EstimatorKind::Spo,
                pd: PdGains {
                    bandwidth: JointVector::repeat(1.0),
                    damping_ratio: 1.0,
                },
            },
            last_leader_velocity: None,
            leader_acceleration: JointVector::zeros(),
            holding: false,
            pending: None,
            friction: FrictionCompensation::off(),
            friction_velocity: JointVector::zeros(),
            friction_state: JointVector::zeros(),
        })
    }

    /// Use the leader's target impedance `z` in the feed-forward of eq 41
    /// from the next tick on (a run-time change, ramped by the caller).
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for a parameter out of range; `z` is
    /// then not used.
    pub fn set_impedance(&mut self, z: TargetImpedance<N>) -> Result<(), ControlError> {
        z.validate()?;
        self.impedance = z;
        Ok(())
    }

    /// The leader's target impedance the feed-forward uses.
    pub fn impedance(&self) -> &TargetImpedance<N> {
        &self.impedance
    }

    /// The same controller with its estimation observer (the one `τ̂_e`
    /// comes from, see [`step`](Self::step)) on gains of its own (default:
    /// the law's observer's). It is outside the tracking loop, so it may be
    /// faster than the law's observer: its lag is what `τ̂_e` misses of a
    /// contact torque that rises or falls (`3/λd` for the triple pole of
    /// eq 34: 50 ms at λd = 60 rad/s, 320 N·m/s × 50 ms = 16 N·m as the tool
    /// meets the wall in `ee-contact`).
    pub fn with_estimation_gains(mut self, gains: SpoGains<N>) -> Self {
        self.estimation = Spo::new(gains);
        self
    }

    /// The estimation observer on `gains` from the next tick on
    /// ([`Spo::retune`]: `τ̂_e` does not jump), its pending `ū` rescaled
    /// to keep `α3 ū`.
    pub fn set_estimation_gains(&mut self, gains: SpoGains<N>) {
        let old = self.estimation.gains().alpha3;
        if let Some((_, u)) = &mut self.pending {
            for j in 0..N {
                u[j] *= old[j] / gains.alpha3[j];
            }
        }
        self.estimation.retune(gains);
    }

    /// The estimation observer's gains in use.
    pub fn estimation_gains(&self) -> &SpoGains<N> {
        self.estimation.gains()
    }

    /// The same controller with another law or estimator (default: TSMCSPO
    /// with the SPO estimate).
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] if a PD gain is out of range.
    pub fn with_law(mut self, law: LawChoice<N>) -> Result<Self, ControlError> {
        law.pd.validate()?;
        if law.controller == ControllerKind::Smcspo {
            self.tsmc = self.tsmc.linear();
        }
        self.law = law;
        Ok(self)
    }

    /// The law and estimator in use.
    pub fn law(&self) -> &LawChoice<N> {
        &self.law
    }

    /// Nominal model in use.
    pub fn model(&self) -> &FollowerModel<N> {
        &self.model
    }

    /// Switching gains `K_sw` (rad/s²) derived from `Γ` and `R_max`.
    pub fn switching_gain(&self) -> &JointVector<N> {
        self.tsmc.switching_gain()
    }

    /// Widen the TSMC's boundary layer on `ŝ` to `phi` (rad/s) from the
    /// next tick on ([`Tsmc::set_boundary_layer`]).
    pub fn set_boundary_layer(&mut self, phi: &JointVector<N>) {
        self.tsmc.set_boundary_layer(phi);
    }

    /// Forget observer state.
    pub fn reset(&mut self) {
        self.spo.reset();
        self.estimation.reset();
        self.last_leader_velocity = None;
        self.leader_acceleration = JointVector::zeros();
        self.holding = false;
        self.pending = None;
        self.friction_velocity = JointVector::zeros();
        self.friction_state = JointVector::zeros();
    }

    /// Enter or leave a controlled (category-1) stop: while holding, the
    /// reference is the pose given as the leader's, at rest, with no
    /// feed-forward acceleration. The target impedance of eq 41 with the
    /// operator's torque gone would still command `−k_f τ̂_e / J_d`: pressed
    /// on a wall, or carrying a model error, that drove the end effector
    /// 12-45° within the 300 ms stop.
    pub fn set_holding(&mut self, on: bool) {
        self.holding = on;
    }

    /// One tick.
    ///
    /// * `theta`: measured joint positions (rad);
    /// * `inertia`: nominal joint inertia `J_n(θ)` at `theta` (kg·m²), the
    ///   diagonal of the nominal mass matrix of eq 1, so that the estimate
    ///   carries only the model's error and not the pose's (the base's
    ///   inertia changes ten-fold with link 2's pitch);
    /// * `gravity`: nominal gravity torque `G_n(θ)` at `theta` (N·m), from the
    ///   arm model the caller owns;
    /// * `actuator`: joint torque the actuators measure they produce (N·m),
    ///   used by both estimates (see below), never by the law;
    /// * `leader`: the latest leader state;
    /// * `dt`: true time since the previous tick (s), the control period on
    ///   time. The observers are advanced over it at the start of the tick,
    ///   with the `ū` of the previous tick ([`Spo::propagate`]), so a late
    ///   tick's observers have predicted over the whole gap before they meet
    ///   its measurement.
    ///
    /// The desired trajectory is the leader's (`x_d = x_m`, `ẋ_d = ẋ_m`) and its
    /// acceleration is the leader's measured acceleration (filtered rate of
    /// `ẋ_m`, [`ImpedanceFeedforward::LeaderRate`]) or, as configured, the
    /// target-impedance acceleration of eqs 41-43 with either sign (ERRATA 8). The actuator mapping is
    /// the inverse of the nominal model the observer assumes (ERRATA 7), in place
    /// of eq 44's `J_s ū + B_s θ̂̇`:
    /// `T = J_n(θ) α3 ū + D_n x̂2 + G_n(θ)`. The PD baseline commands
    /// `T = K_p (x_m − θ) + K_d (ẋ_m − x̂2) + G_n(θ)` instead.
    ///
    /// ## Two observers: one for the law, one for the estimate
    /// The observer that feeds the law (`ψ̂` cancelled in eq 28) is advanced
    /// with the torque requested of the actuators, so its `ψ̂` holds every
    /// error between request and motion, the actuators' own included, and the
    /// law cancels them all. That is right for tracking and wrong for the
    /// reaction torque of eq 47: a servo valve with spool overlap holds a load
    /// with its spool inside the deadband, the chamber pressures rise with the
    /// load while the request does not change, and that observer never sees
    /// the contact (in `ee-contact` it read −17 N·m on link 2 against a true
    /// 656 N·m, and +300 N·m on the end effector in free space: the
    /// P force loop's offset through the valve's deadband and null bias).
    /// So `τ̂_e = −J_n ψ̂` (eq 47) is taken from a second observer with the
    /// same gains and equations 15-18, advanced with the torque the
    /// actuators measure they deliver (`actuator`: chamber pressures × nominal
    /// areas × moment arm; the base drive's torque). Its `ψ` holds the
    /// reaction torque and the arm's model errors, not the actuators'.
    /// A departure from 000, which feeds one observer with the command.
    ///
    /// ## Friction the model knows
    /// Between the pressures and the joint are the seals: the measured
    /// torque carries their friction, and eq 47 read it as reaction torque
    /// (in `ee-contact` the tool slides along the tilted wall at 0.1-2°/s,
    /// and the end effector's estimate was 20-28 N·m high, link 2's 55-75 N·m
    /// low, about the seals' `F_c r` of 15 and 36 N·m, more at the slow
    /// slide's Stribeck level). With [`FrictionCompensation::estimate`] the
    /// estimation observer is advanced with the measured torque less
    /// `F_c sat(v̄/width)`, `v̄` its own velocity low-passed
    /// ([`FRICTION_VELOCITY_TIME_CONSTANT`]). A joint at rest is taken as
    /// free of friction: stuck, its friction is anything within break-away,
    /// which no actuator-side estimate can know.
    ///
    /// A joint with a friction memory ([`FrictionCompensation::memory`])
    /// takes `F_c z` instead, `z` Dahl's state, which follows the joint's
    /// displacement: link 2 stands in free space in a stick-slip cycle
    /// (slips of 0.01-0.05° at 0.2-2°/s, about once a second, the law's
    /// observer integrating through the seals' break-away), too short and
    /// slow for `sat(v̄/width)` to take the friction out while it slides;
    /// Dahl's `z` reaches ±1 within a few `x0` of each slip and keeps its
    /// sign between slips. Still no stiction: a stuck joint's friction
    /// beyond `F_c` is not estimated. Both are departures from 000, whose
    /// eqs 45-48 read the whole perturbation, friction included, as the
    /// reaction torque; `τ̂_e` stays eq 47's `−J_n ψ̂` of the observer so fed.
    pub fn step(
        &mut self,
        theta: &JointVector<N>,
        inertia: &JointVector<N>,
        gravity: &JointVector<N>,
        actuator: &JointVector<N>,
        leader: &LeaderState<N>,
        dt: f64,
    ) -> FollowerOutput<N> {
        if let Some((u, u_measured)) = &self.pending {
            self.spo.propagate(u, dt);
            self.estimation.propagate(u_measured, dt);
        }
        let est = self.spo.observe(theta);
        let measured = self.estimation.observe(theta);
        let friction = self.estimated_friction(&measured.velocity, dt);
        let tau_e = match self.law.estimator {
            EstimatorKind::Spo => reaction_torque(inertia, &measured.perturbation),
            EstimatorKind::Pressure => actuator - gravity,
        };
        let acceleration = if self.holding {
            JointVector::zeros()
        } else if self.feedforward == ImpedanceFeedforward::LeaderRate {
            if let Some(last) = self.last_leader_velocity {
                let raw = (leader.velocity - last) / dt;
                let k = dt / (LEADER_RATE_TIME_CONSTANT + dt);
                let filtered = self.leader_acceleration + (raw - self.leader_acceleration) * k;
                // A non-finite velocity must not stick in the filter; the
                // station faults on it this tick anyway.
                if filtered.iter().all(|a| a.is_finite()) {
                    self.leader_acceleration = filtered;
                }
            }
            if leader.velocity.iter().all(|v| v.is_finite()) {
                self.last_leader_velocity = Some(leader.velocity);
            }
            self.leader_acceleration
        } else {
            self.impedance.acceleration(
                &leader.position,
                &leader.velocity,
                &leader.operator_torque,
                &tau_e,
            ) * self.feedforward.factor()
        };
        let reference = Reference {
            position: leader.position,
            velocity: leader.velocity,
            acceleration,
        };
        let alpha3 = self.spo.gains().alpha3;
        let law = match self.law.controller {
            ControllerKind::Tsmcspo | ControllerKind::Smcspo => {
                Some(self.tsmc.control(self.spo.gains(), &est, &reference))
            }
            ControllerKind::Pd => None,
        };
        let mut torque = JointVector::zeros();
        let mut ubar = JointVector::zeros();
        let mut saturated = false;
        for j in 0..N {
            let m = &self.model;
            // Coulomb friction ahead of the leader's motion (SPO laws only;
            // the PD baseline is as the issue defines it).
            let ff = match (&law, self.holding) {
                (Some(_), false) => {
                    self.friction
                        .torque(j, self.friction.feedforward, leader.velocity[j])
                }
                _ => 0.0,
            };
            let t = match &law {
                Some(law) => {
                    inertia[j] * alpha3[j] * law.ubar[j]
                        + m.damping[j] * est.velocity[j]
                        + gravity[j]
                        + ff
                }
                None => {
                    let (kp, kd) = self.law.pd.gains(j, inertia[j]);
                    kp * (leader.position[j] - theta[j])
                        + kd * (leader.velocity[j] - est.velocity[j])
                        + gravity[j]
                }
            };
            let lim = m.torque_limit[j];
            // A non-finite torque is passed on, never hidden: the station
            // faults on it and writes its safe command (replacing it by 0
            // would drop the arm under gravity with no fault raised).
            // `clamp` would turn an infinite torque into full actuation.
            let applied = if t.is_finite() { t.clamp(-lim, lim) } else { t };
            saturated |= applied != t;
            torque[j] = applied;
            // The observer sees the control actually requested of the
            // actuator, the friction it was meant to overcome taken out.
            let u = (applied - ff - m.damping[j] * est.velocity[j] - gravity[j])
                / (inertia[j] * alpha3[j]);
            ubar[j] = if u.is_finite() { u } else { 0.0 };
        }
        let mut ubar_measured = JointVector::zeros();
        let alpha3_estimation = self.estimation.gains().alpha3;
        for j in 0..N {
            let u = (actuator[j]
                - friction[j]
                - self.model.damping[j] * measured.velocity[j]
                - gravity[j])
                / (inertia[j] * alpha3_estimation[j]);
            ubar_measured[j] = if u.is_finite() { u } else { 0.0 };
        }
        self.pending = Some((ubar, ubar_measured));
        FollowerOutput {
            torque,
            reaction_torque: tau_e,
            estimate: est,
            sliding: law.map_or(JointVector::zeros(), |l| l.sliding),
            saturated,
        }
    }

    /// One tick of another scheme's law ([`crate::scheme::bilateral`]): the
    /// same two observers as [`step`](Self::step), but the joint torque is
    /// `law(estimate, τ̂_e) + G_n(θ)` (N·m), clamped to the limit, in place
    /// of the tracking law. `τ̂_e` is eq 47 from the estimation observer.
    /// A non-finite torque is passed on for the station to fault on.
    pub fn step_torque(
        &mut self,
        theta: &JointVector<N>,
        inertia: &JointVector<N>,
        gravity: &JointVector<N>,
        actuator: &JointVector<N>,
        dt: f64,
        law: impl FnOnce(&SpoEstimate<N>, &JointVector<N>) -> JointVector<N>,
    ) -> FollowerOutput<N> {
        let est = self.spo.observe(theta);
        let measured = self.estimation.observe(theta);
        let friction = self.estimated_friction(&measured.velocity, dt);
        let tau_e = match self.law.estimator {
            EstimatorKind::Spo => reaction_torque(inertia, &measured.perturbation),
            EstimatorKind::Pressure => actuator - gravity,
        };
        let wanted = law(&est, &tau_e) + gravity;
        let alpha3 = self.spo.gains().alpha3;
        let m = self.model;
        let mut torque = JointVector::zeros();
        let mut ubar = JointVector::zeros();
        let mut ubar_measured = JointVector::zeros();
        let mut saturated = false;
        for j in 0..N {
            let lim = m.torque_limit[j];
            // Non-finite passed on, as in the law above: never full actuation.
            let applied = if wanted[j].is_finite() {
                wanted[j].clamp(-lim, lim)
            } else {
                wanted[j]
            };
            saturated |= applied != wanted[j];
            torque[j] = applied;
            let scale = inertia[j] * alpha3[j];
            let u = (applied - m.damping[j] * est.velocity[j] - gravity[j]) / scale;
            ubar[j] = if u.is_finite() { u } else { 0.0 };
            let u = (actuator[j] - friction[j] - m.damping[j] * measured.velocity[j] - gravity[j])
                / (inertia[j] * self.estimation.gains().alpha3[j]);
            ubar_measured[j] = if u.is_finite() { u } else { 0.0 };
        }
        self.spo.advance(&ubar, dt);
        self.estimation.advance(&ubar_measured, dt);
        FollowerOutput {
            torque,
            reaction_torque: tau_e,
            estimate: est,
            sliding: JointVector::zeros(),
            saturated,
        }
    }
}

#[cfg(test)]
mod tests;
