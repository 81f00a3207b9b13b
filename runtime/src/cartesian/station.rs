//! The 6-DOF system's stations: the master ([`MasterStation`]) and the
//! slave ([`SlaveStation`]), each a tick function behind a hardware trait,
//! as the 3-DOF stations of `teleop_control::station` are.
//!
//! The safety stage, before and after the law:
//! * master: the encoders go through the pantograph's kinematics with its
//!   tip-distance check (a failure is [`Fault::MasterKinematics`]); the
//!   slave's wrench must be finite and within [`MasterLimits::wrench_max`];
//! * slave: the encoders finite and inside the joint limits of Table 2.1
//!   plus a margin; the master's pose finite with a unit quaternion, its
//!   twist within [`SlaveLimits`]; the tool within
//!   [`SlaveLimits::max_following_error`] of the pose of its joint
//!   reference while engaged;
//! * both: every torque finite.
//!
//! Any failure writes zero torque and latches the fault until
//! [`MasterStation::clear_fault`] / [`SlaveStation::clear_fault`]. An inverse
//! kinematics with no feasible solution is not a fault: the slave holds its
//! last reference (001 §4.2.1) and the tick says so. Nothing here allocates,
//! locks, logs or reads a clock.

use nalgebra::{Isometry3, SVector};
use teleop_control::cartesian::follower::{CartesianFollower, FollowerOutput, FollowerParams};
use teleop_control::cartesian::leader::{CartesianLeader, LeaderOutput};
use teleop_control::cartesian::packet::{DownPacket, UpPacket};
use teleop_control::cartesian::scheme::SchemeParams;
use teleop_control::cartesian::slave::{CrsGains, CrsNominal, CrsTsmcspo};
use teleop_control::cartesian::Twist;
use teleop_control::clutch::Phase;
use teleop_control::error::ControlError;
use teleop_control::kinematics::crs_a465;
use teleop_control::spo::SpoGains;
use teleop_control::station::{Fault, RemoteVariable};

/// The slave's joint vector (rad, rad/s, N·m).
pub type SlaveJoints = SVector<f64, 6>;
/// The master's joint vector: seven motors (rad, N·m).
pub type MasterJoints = SVector<f64, 7>;

/// The twin pantograph as the master station sees it.
pub trait MasterHardware {
    /// The encoder angles (rad) and the clutch button, at the start of a tick.
    fn read(&mut self) -> (MasterJoints, bool);
    /// Motor torques (N·m) until the next tick.
    fn write(&mut self, torque: &MasterJoints);
}

/// The CRS A465 as the slave station sees it.
pub trait SlaveHardware {
    /// The encoder angles (rad) and the torque the drives applied over the
    /// last tick (N·m, their current times the torque constant).
    fn read(&mut self) -> (SlaveJoints, SlaveJoints);
    /// Joint torques (N·m) until the next tick.
    fn write(&mut self, torque: &SlaveJoints);
}

/// What the master accepts from the slave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MasterLimits {
    /// Largest |component| of the wrench received (N, N·m).
    pub wrench_max: f64,
}

/// What the slave accepts from the master and from its own sensors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlaveLimits {
    /// Joint ranges the encoders must read within (rad): Table 2.1's limits
    /// widened by a margin for the hard stops' give.
    pub position: (SlaveJoints, SlaveJoints),
    /// Largest |component| of a received handle position (m).
    pub pose_max: f64,
    /// Largest |v| component of the received twist (m/s).
    pub linear_speed_max: f64,
    /// Largest |ω| component of the received twist (rad/s).
    pub angular_speed_max: f64,
    /// Largest tool distance from the clutch's reference while engaged (m).
    pub max_following_error: f64,
}

impl SlaveLimits {
    /// The limits for the A465 with `max_following_error` (m): joint limits
    /// plus 5°, handle within 2 m of the master's base, 5 m/s and 50 rad/s.
    pub fn crs_a465(max_following_error: f64) -> Self {
        let margin = SlaveJoints::repeat(5f64.to_radians());
        let (lo, hi) = crs_a465::limits();
        Self {
            position: (lo - margin, hi + margin),
            pose_max: 2.0,
            linear_speed_max: 5.0,
            angular_speed_max: 50.0,
            max_following_error,
        }
    }
}

/// One master tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MasterTick {
    /// The encoders read.
    pub encoders: MasterJoints,
    /// The law's output (torque written, packet for the slave).
    pub output: LeaderOutput,
}

/// The master station: [`CartesianLeader`] and its safety stage.
#[derive(Debug, Clone)]
pub struct MasterStation {
    law: CartesianLeader,
    limits: MasterLimits,
    fault: Option<Fault>,
    /// The newest packet from the slave.
    up: UpPacket,
}

fn first_bad(values: &[f64], max: f64) -> Option<(usize, f64)> {
    values
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && v.abs() <= max))
        .map(|(i, &v)| (i, v))
}

impl MasterStation {
    /// The station around `law`.
    pub fn new(law: CartesianLeader, limits: MasterLimits) -> Self {
        Self {
            law,
            limits,
            fault: None,
            up: UpPacket::idle(),
        }
    }

    /// The latched fault.
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    /// Clear the fault and restart the law (an operator's action).
    pub fn clear_fault(&mut self) {
        self.fault = None;
        self.law.reset();
        self.up = UpPacket::idle();
    }

    /// A packet from the slave; an invalid one latches the fault and is not used.
    pub fn receive(&mut self, up: &UpPacket) {
        match first_bad(up.wrench.as_slice(), self.limits.wrench_max) {
            Some((i, v)) => {
                self.fault.get_or_insert(Fault::InvalidRemote {
                    joint: i,
                    variable: RemoteVariable::Wrench,
                    value: v,
                    limit: self.limits.wrench_max,
                });
            }
            None => self.up = *up,
        }
    }

    /// One tick of period `dt` (s): read, the law, write.
    ///
    /// # Errors
    /// The latched [`Fault`]; zero torque has been written.
    pub fn step(&mut self, hw: &mut impl MasterHardware, dt: f64) -> Result<MasterTick, Fault> {
        let (encoders, button) = hw.read();
        let result = match self.fault {
            Some(f) => Err(f),
            None => self
                .law
                .step(&encoders, button, &self.up, dt)
                .map_err(Fault::MasterKinematics)
                .and_then(|o| match o.torque.iter().position(|t| !t.is_finite()) {
                    Some(joint) => Err(Fault::NonFiniteCommand { joint }),
                    None => Ok(o),
                }),
        };
        match result {
            Ok(output) => {
                hw.write(&output.torque);
                Ok(MasterTick { encoders, output })
            }
            Err(f) => {
                hw.write(&MasterJoints::zeros());
                self.fault = Some(f);
                Err(f)
            }
        }
    }
}

/// One slave tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlaveTick {
    /// The encoders read.
    pub encoders: SlaveJoints,
    /// The tool pose at the encoders (forward kinematics, base frame).
    pub tool: Isometry3<f64>,
    /// The law's output (torque written, packet for the master).
    pub output: FollowerOutput,
}

/// What the slave's law is built from, so it can be built afresh at the
/// arm's pose (after the amplifiers were off, the arm may have moved).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlaveRecipe {
    /// Clutch, rates, damping, Table 4.3, wrench source.
    pub params: FollowerParams,
    /// The nominal model TSMCSPO inverts.
    pub nominal: CrsNominal,
    /// TSMCSPO's gains.
    pub gains: CrsGains,
    /// Gains of the estimation observer (`τ̂_e`), `None`: `gains.spo`.
    pub estimation: Option<SpoGains<6>>,
    /// The scheme and its gains (the TSMCSPO's SPO observes under every one).
    pub scheme: SchemeParams,
    /// Control period (s).
    pub dt: f64,
}

impl SlaveRecipe {
    /// The law starting with the arm at `q` (rad): the clutch holds that
    /// pose until the operator's first release inside the workspace.
    ///
    /// # Errors
    /// [`ControlError`] for a refused gain or parameter.
    pub fn build(&self, q: &SlaveJoints) -> Result<CartesianFollower, ControlError> {
        let mut law = CrsTsmcspo::new(self.nominal, self.gains, q, self.dt)?;
        if let Some(g) = self.estimation {
            law = law.with_estimation_gains(g);
        }
        CartesianFollower::new(self.params, law, q)?.with_scheme(&self.scheme)
    }
}

/// The slave station: [`CartesianFollower`] and its safety stage.
#[derive(Debug, Clone)]
pub struct SlaveStation {
    law: CartesianFollower,
    recipe: SlaveRecipe,
    limits: SlaveLimits,
    fault: Option<Fault>,
    /// The newest packet from the master, `None` before the first.
    down: Option<DownPacket>,
    /// Ticks whose inverse kinematics had no feasible solution.
    no_solution_ticks: u64,
}

impl SlaveStation {
    /// The station with the law of `recipe` starting at `q0` (rad).
    ///
    /// # Errors
    /// [`ControlError`] for a refused gain or parameter.
    pub fn new(
        recipe: SlaveRecipe,
        q0: &SlaveJoints,
        limits: SlaveLimits,
    ) -> Result<Self, ControlError> {
        Ok(Self {
            law: recipe.build(q0)?,
            recipe,
            limits,
            fault: None,
            down: None,
            no_solution_ticks: 0,
        })
    }

    /// The latched fault.
    pub fn fault(&self) -> Option<Fault> {
        self.fault
    }

    /// The station's limits.
    pub fn limits(&self) -> &SlaveLimits {
        &self.limits
    }

    /// Ticks so far on which no inverse-kinematics solution was feasible.
    pub fn no_solution_ticks(&self) -> u64 {
        self.no_solution_ticks
    }

    /// The clutch's phase.
    pub fn phase(&self) -> Phase {
        self.law.phase()
    }

    /// Clear the fault and forget the master's last packet.
    pub fn clear_fault(&mut self) {
        self.fault = None;
        self.down = None;
    }

    /// Clear the fault and build the law afresh with the arm at `q` (rad,
    /// the encoders now): it holds that pose, and the clutch waits for the
    /// operator's release inside the workspace again (001 §5.6(3)). An
    /// encoder reading that fails the checks latches its fault instead.
    pub fn restart(&mut self, q: &SlaveJoints) {
        self.clear_fault();
        if let Err(f) = self.sensors(q) {
            self.fault = Some(f);
            return;
        }
        match self.recipe.build(q) {
            Ok(law) => self.law = law,
            Err(_) => self.fault = Some(Fault::NonFiniteSensor { joint: 0 }),
        }
    }

    /// A packet from the master; an invalid one latches the fault and is not used.
    pub fn receive(&mut self, down: &DownPacket) {
        match self.check(down) {
            Ok(()) => self.down = Some(*down),
            Err(f) => {
                self.fault.get_or_insert(f);
            }
        }
    }

    fn check(&self, d: &DownPacket) -> Result<(), Fault> {
        let l = &self.limits;
        let bad = |variable, (joint, value), limit| Fault::InvalidRemote {
            joint,
            variable,
            value,
            limit,
        };
        let p = d.pose.translation.vector;
        if let Some(b) = first_bad(p.as_slice(), l.pose_max) {
            return Err(bad(RemoteVariable::MasterPose, b, l.pose_max));
        }
        let q = d.pose.rotation.coords;
        if let Some((i, v)) = first_bad(q.as_slice(), 1.0 + 1e-6) {
            return Err(bad(RemoteVariable::MasterPose, (3 + i, v), 1.0));
        }
        if (q.norm() - 1.0).abs() > 1e-6 {
            return Err(bad(RemoteVariable::MasterPose, (3, q.norm()), 1.0));
        }
        let tw = &d.twist;
        if let Some(b) = first_bad(&tw.as_slice()[..3], l.linear_speed_max) {
            return Err(bad(RemoteVariable::MasterTwist, b, l.linear_speed_max));
        }
        if let Some((i, v)) = first_bad(&tw.as_slice()[3..], l.angular_speed_max) {
            return Err(bad(
                RemoteVariable::MasterTwist,
                (3 + i, v),
                l.angular_speed_max,
            ));
        }
        Ok(())
    }

    fn sensors(&self, theta: &SlaveJoints) -> Result<(), Fault> {
        let (lo, hi) = &self.limits.position;
        for (joint, &value) in theta.iter().enumerate() {
            if !value.is_finite() {
                return Err(Fault::NonFiniteSensor { joint });
            }
            if value < lo[joint] || value > hi[joint] {
                return Err(Fault::PositionOutOfRange {
                    joint,
                    value,
                    min: lo[joint],
                    max: hi[joint],
                });
            }
        }
        Ok(())
    }

    /// One tick of period `dt` (s) with a force sensor's wrench if there is
    /// one: read, check, the law, check, write. Before the master's first
    /// packet the slave holds where it is (the law's start pose).
    ///
    /// # Errors
    /// The latched [`Fault`]; zero torque has been written.
    pub fn step(
        &mut self,
        hw: &mut impl SlaveHardware,
        sensor: Option<&Twist>,
        dt: f64,
    ) -> Result<SlaveTick, Fault> {
        let (theta, applied) = hw.read();
        let result = self.compute(&theta, &applied, sensor, dt);
        match result {
            Ok(tick) => {
                hw.write(&tick.output.torque);
                Ok(tick)
            }
            Err(f) => {
                hw.write(&SlaveJoints::zeros());
                self.fault = Some(f);
                Err(f)
            }
        }
    }

    fn compute(
        &mut self,
        theta: &SlaveJoints,
        applied: &SlaveJoints,
        sensor: Option<&Twist>,
        dt: f64,
    ) -> Result<SlaveTick, Fault> {
        if let Some(f) = self.fault {
            return Err(f);
        }
        self.sensors(theta)?;
        let tool = crs_a465::chain().forward(theta);
        // Before the first packet: a still master at the slave's own pose,
        // button up (the clutch stays in its start-up phase).
        let down = self.down.unwrap_or(DownPacket {
            tick: 0,
            pose: tool,
            twist: Twist::zeros(),
            button: false,
            wave: Twist::zeros(),
        });
        let output = self
            .law
            .step(theta, &down, applied, sensor, dt)
            .map_err(|_| Fault::InvalidRemote {
                joint: 0,
                variable: RemoteVariable::MasterPose,
                value: f64::NAN,
                limit: self.limits.pose_max,
            })?;
        if let Some(joint) = output.torque.iter().position(|t| !t.is_finite()) {
            return Err(Fault::NonFiniteCommand { joint });
        }
        if output.no_solution {
            self.no_solution_ticks += 1;
        }
        if output.phase == Phase::Engaged {
            // Against the joint reference the law tracks (the selected
            // inverse-kinematics solution, or the last one held), so a
            // target out of reach holds the arm rather than faulting it.
            let target = crs_a465::chain().forward(&output.joint_reference.position);
            let e = (tool.translation.vector - target.translation.vector).norm();
            // A NaN (a reference the kinematics could not give) faults too.
            if e.is_nan() || e > self.limits.max_following_error {
                return Err(Fault::ToolFollowingError {
                    value: e,
                    limit: self.limits.max_following_error,
                });
            }
        }
        Ok(SlaveTick {
            encoders: *theta,
            tool,
            output,
        })
    }
}

#[cfg(test)]
mod tests;
