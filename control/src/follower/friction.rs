//! The seal and bearing friction the follower's nominal model knows, and
//! where the follower uses it ([`FollowerController::step`](super::FollowerController::step)).

use super::FollowerController;
use crate::error::{check_range, ControlError};
use crate::JointVector;

/// Time constant of the low-pass on the estimation observer's velocity that
/// judges the direction of the seal friction (s): the encoders' one-count
/// noise through the λd = 60 rad/s observer is about 0.04°/s, as large as
/// the tool's slide along the wall while it is held there.
pub const FRICTION_VELOCITY_TIME_CONSTANT: f64 = 0.02;

/// The Coulomb friction of the seals and bearings that the nominal model
/// knows (the datasheet's, or `teleop identify`'s fit), and where the
/// follower uses it. Off (all zero) unless configured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionCompensation<const N: usize> {
    /// Coulomb friction per joint as a joint torque (N·m), ≥ 0.
    pub coulomb: JointVector<N>,
    /// Share of it taken out of the measured actuator torque before the
    /// estimation observer, along the joint's velocity (0 = none), 0 ..= 2.
    pub estimate: f64,
    /// Share of it added to the tracking law's command along the leader's
    /// velocity (0 = none), 0 ..= 2.
    pub feedforward: f64,
    /// Speed at which the friction's direction counts as certain (rad/s),
    /// > 0: the friction taken is `F_c sat(v / width)`.
    pub velocity_width: f64,
    /// Per joint, the displacement over which the estimate's friction
    /// builds up to `F_c` after the joint starts to slide, and which it then
    /// keeps while the joint stands (rad), 0 ..= 0.1 (a Dahl model,
    /// [`Self::memory_state`]); 0 = the velocity law `sat(v / width)`.
    pub memory: JointVector<N>,
}

impl<const N: usize> FrictionCompensation<N> {
    /// No compensation.
    pub fn off() -> Self {
        Self {
            coulomb: JointVector::zeros(),
            estimate: 0.0,
            feedforward: 0.0,
            velocity_width: 1.0,
            memory: JointVector::zeros(),
        }
    }

    /// Check ranges.
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] for the first parameter out of range.
    pub fn validate(&self) -> Result<(), ControlError> {
        for j in 0..N {
            check_range(j, "coulomb", self.coulomb[j], 0.0, 1e5)?;
        }
        check_range(0, "friction_estimate", self.estimate, 0.0, 2.0)?;
        check_range(0, "friction_feedforward", self.feedforward, 0.0, 2.0)?;
        check_range(0, "friction_velocity", self.velocity_width, 1e-9, 10.0)?;
        for j in 0..N {
            check_range(j, "friction_memory", self.memory[j], 0.0, 0.1)?;
        }
        Ok(())
    }

    /// The friction state `z ∈ [−1, 1]` of joint `j` after a displacement
    /// `dx` (rad) from state `z`: Dahl's model, `dz/dx = (1 − z sgn(dx)) / x0`
    /// with `x0` = [`memory`](Self::memory) (P. R. Dahl, "A solid friction
    /// model", Aerospace Corp. TOR-0158, 1968; 000 has no friction model).
    /// The friction follows the joint's *displacement*, not its speed: it
    /// reaches `F_c` within a few `x0` of sliding, however slowly, and a
    /// joint that stops keeps the friction of its last slide until it moves
    /// the other way. A non-finite `dx` leaves `z` as it was.
    pub(super) fn memory_state(&self, j: usize, z: f64, dx: f64) -> f64 {
        let next = z + dx / self.memory[j] * (1.0 - z * dx.signum());
        if next.is_finite() {
            next.clamp(-1.0, 1.0)
        } else {
            z
        }
    }

    /// `share · F_c,j · sat(v / width)` (N·m).
    pub(super) fn torque(&self, j: usize, share: f64, v: f64) -> f64 {
        let t = share * self.coulomb[j] * crate::math::sat(v, self.velocity_width);
        if t.is_finite() {
            t
        } else {
            0.0
        }
    }
}

impl<const N: usize> FollowerController<N> {
    /// The same controller with the model's Coulomb friction compensated
    /// (default: none; see [`step`](FollowerController::step)).
    ///
    /// # Errors
    /// [`ControlError::OutOfRange`] if a parameter is out of range.
    pub fn with_friction(
        mut self,
        friction: FrictionCompensation<N>,
    ) -> Result<Self, ControlError> {
        friction.validate()?;
        self.friction = friction;
        Ok(self)
    }

    /// The seal friction taken out of the measured actuator torque (N·m)
    /// after the estimation observer's `velocity` (rad/s) was seen over
    /// `dt` (s): along its low-passed velocity, or, on a joint with a
    /// friction memory, along its Dahl state, advanced by `velocity · dt`
    /// ([`FrictionCompensation::memory_state`]).
    pub(super) fn estimated_friction(
        &mut self,
        velocity: &JointVector<N>,
        dt: f64,
    ) -> JointVector<N> {
        if velocity.iter().all(|v| v.is_finite()) {
            let k = dt / (FRICTION_VELOCITY_TIME_CONSTANT + dt);
            self.friction_velocity += (velocity - self.friction_velocity) * k;
        }
        let f = self.friction;
        JointVector::from_fn(|j, _| {
            if f.memory[j] > 0.0 {
                let z = f.memory_state(j, self.friction_state[j], velocity[j] * dt);
                self.friction_state[j] = z;
                let t = f.estimate * f.coulomb[j] * z;
                if t.is_finite() {
                    t
                } else {
                    0.0
                }
            } else {
                f.torque(j, f.estimate, self.friction_velocity[j])
            }
        })
    }
}
