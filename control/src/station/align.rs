//! The stations' alignment phase ([`crate::align`]): the follower tracks a
//! rate-limited path to the leader's pose under TSMCSPO, the leader holds
//! with a soft spring, both behind the same safety stage as teleoperation.

use super::{
    FollowerHardware, FollowerStation, FollowerTick, JointLimits, LeaderHardware, LeaderStation,
    LeaderTick, FOLLOWER_JOINTS,
};
use crate::align::{FollowerAlignment, HoldSpring};
use crate::supervision::Fault;
use crate::JointVector;
use nalgebra::Vector3;

impl FollowerStation {
    /// The joint limits the station checks.
    pub fn limits(&self) -> &JointLimits<FOLLOWER_JOINTS> {
        &self.limits
    }

    /// One control period of the alignment: read → the leader's pose
    /// `leader` (rad) checked against the joint limits → the path's next
    /// point ([`FollowerAlignment::step`]) → TSMCSPO tracking it with no
    /// acceleration feed-forward (as in a controlled stop) → the checks and
    /// the force loops of [`tick_timed`](Self::tick_timed) → write. Returns
    /// the tick and whether the follower is aligned. Any failure writes
    /// [`super::FollowerActuation::SAFE`] and latches the fault.
    pub fn align(
        &mut self,
        hw: &mut impl FollowerHardware,
        alignment: &mut FollowerAlignment<FOLLOWER_JOINTS>,
        leader: &Vector3<f64>,
        dt: f64,
        elapsed: f64,
    ) -> (FollowerTick, bool) {
        let sensors = hw.read();
        let mut aligned = false;
        let result = match self.fault {
            Some(f) => Err(f),
            None => self
                .limits
                .check_leader(leader, &Vector3::zeros(), &Vector3::zeros())
                .and_then(|()| {
                    let step = alignment.step(leader, &sensors.positions, elapsed.max(dt));
                    aligned = step.aligned;
                    self.controller.set_holding(true);
                    self.compute(&sensors, &step.reference, dt, elapsed)
                }),
        };
        let tick = self.finish(hw, sensors, result);
        (tick, aligned && tick.fault.is_none())
    }
}

impl<const N: usize> LeaderStation<N> {
    /// One control period while the follower aligns: read → check the
    /// encoders → the observer, with the motor torque of the soft spring
    /// about `anchor` (rad) on its estimates ([`HoldSpring::torque`]),
    /// clamped to the motor limit → write. The observer integrates the true
    /// time since the previous tick, `elapsed` (s), but never less than `dt`.
    pub fn hold(
        &mut self,
        hw: &mut impl LeaderHardware<N>,
        spring: &HoldSpring<N>,
        anchor: &JointVector<N>,
        dt: f64,
        elapsed: f64,
    ) -> LeaderTick<N> {
        let positions = hw.read();
        let result = match self.fault {
            Some(f) => Err(f),
            None => self.limits.check_positions(&positions).and_then(|()| {
                let out = self
                    .controller
                    .step_torque(&positions, elapsed.max(dt), |est, _| {
                        spring.torque(&est.position, &est.velocity, anchor)
                    });
                match (0..N).find(|&j| !out.torque[j].is_finite()) {
                    Some(j) => Err(Fault::NonFiniteCommand { joint: j }),
                    None => Ok(out),
                }
            }),
        };
        self.finish(hw, positions, result)
    }
}

impl FollowerStation {
    /// Start teleoperation straight after the alignment: the scheme's law
    /// restarts, the controller keeps its observer's estimates (it has held
    /// the arm under control all along; a reset would drop the model error
    /// it estimated, a bump on link 2).
    pub fn engage(&mut self) {
        self.controller.set_holding(false);
        if let Some(law) = self.law.as_mut() {
            law.reset();
        }
    }
}
