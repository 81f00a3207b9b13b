//! The stations under a scheme's pair of laws ([`crate::scheme::bilateral`]):
//! per packet `receive`, per tick `step`, which returns the packet to send.

use super::{
    FollowerHardware, FollowerSensors, FollowerStation, FollowerTick, LeaderHardware,
    LeaderStation, LeaderTick, FOLLOWER_JOINTS,
};
use crate::follower::FollowerOutput;
use crate::leader::LeaderOutput;
use crate::scheme::bilateral::{
    Downlink, FollowerCommand, FollowerInput, FollowerLaw, LeaderCommand, LeaderLaw, Scheme, Uplink,
};
use crate::station::FollowerActuation;
use crate::supervision::Fault;
use crate::JointVector;
use nalgebra::Vector3;

impl FollowerStation {
    /// The same station running a scheme's follower law
    /// ([`step`](Self::step)); without one, only [`tick`](Self::tick).
    pub fn with_law(mut self, law: FollowerLaw<FOLLOWER_JOINTS>) -> Self {
        self.law = Some(law);
        self
    }

    /// The scheme's law, if any.
    pub fn law(&self) -> Option<&FollowerLaw<FOLLOWER_JOINTS>> {
        self.law.as_ref()
    }

    /// A new session: the scheme's law starts its channel again
    /// ([`FollowerLaw::new_session`]).
    pub fn new_session(&mut self) {
        if let Some(law) = self.law.as_mut() {
            law.new_session();
        }
    }

    /// A packet from the leader, for the scheme's law (every one that
    /// arrives, in arrival order).
    pub fn receive(&mut self, packet: &Downlink<FOLLOWER_JOINTS>) {
        if let Some(law) = self.law.as_mut() {
            law.receive(packet);
        }
    }

    /// One control period under the scheme's law ([`with_law`](Self::with_law)):
    /// as [`tick_timed`](Self::tick_timed) with the leader's state from the
    /// newest packet, and the law's command (TSMCSPO tracking, or a torque
    /// through the force loops). `sensed` is the force/torque sensor's
    /// reading as joint torque (N·m), if one is fitted. Returns the tick and
    /// the packet for the leader (index 0, which no receiver holds, when
    /// faulted or without a law). A passivity-observer streak past its
    /// limit is a fault ([`Fault::Passivity`]).
    pub fn step(
        &mut self,
        hw: &mut impl FollowerHardware,
        sensed: Option<&Vector3<f64>>,
        dt: f64,
        elapsed: f64,
    ) -> (FollowerTick, Uplink<FOLLOWER_JOINTS>) {
        let sensors = hw.read();
        let result = match (self.fault, self.law.is_some()) {
            (Some(f), _) => Err(f),
            (None, false) => Err(Fault::NonFiniteCommand { joint: 0 }),
            (None, true) => self.compute_law(&sensors, sensed, dt, elapsed),
        };
        let tick = self.finish(hw, sensors, result);
        let packet = match (&tick.output, self.law.as_mut()) {
            (Some(o), Some(law)) => {
                let tracked = law.scheme().tracks();
                law.packet(
                    &sensors.positions,
                    tracked.then_some(&o.estimate.velocity),
                    tracked.then_some(&o.reaction_torque),
                    dt,
                )
            }
            _ => Uplink::at_rest(sensors.positions),
        };
        (tick, packet)
    }

    fn compute_law(
        &mut self,
        s: &FollowerSensors,
        sensed: Option<&Vector3<f64>>,
        dt: f64,
        elapsed: f64,
    ) -> Result<(FollowerOutput<FOLLOWER_JOINTS>, FollowerActuation), Fault> {
        let Some(law) = self.law.as_mut() else {
            return Err(Fault::NonFiniteCommand { joint: 0 });
        };
        if let Some(v) = law.observer().violation() {
            return Err(Fault::Passivity {
                energy: v.energy,
                ticks: v.ticks,
            });
        }
        let leader = law.reference();
        if law.scheme().tracks() {
            return self.compute(s, &leader, dt, elapsed);
        }
        let q = s.positions;
        self.check(s, &leader, dt, elapsed)?;
        let (inertia, gravity, actuator) = self.model_at(s);
        let Some(law) = self.law.as_mut() else {
            return Err(Fault::NonFiniteCommand { joint: 0 });
        };
        let out = self.controller.step_torque(
            &q,
            &inertia,
            &gravity,
            &actuator,
            elapsed.max(dt),
            |_, tau_e| {
                let input = FollowerInput {
                    position: q,
                    reaction_torque: *tau_e,
                    sensed_torque: sensed.copied(),
                    dt,
                };
                match law.command(&input) {
                    FollowerCommand::Torque(t) => t,
                    FollowerCommand::Track(_) => Vector3::repeat(f64::NAN),
                }
            },
        );
        self.actuate(s, out, elapsed)
    }
}

impl<const N: usize> LeaderStation<N> {
    /// The same station running a scheme's leader law
    /// ([`step`](Self::step)); without one, only [`tick`](Self::tick).
    pub fn with_law(mut self, law: LeaderLaw<N>) -> Self {
        self.law = Some(law);
        self
    }

    /// The scheme's law, if any.
    pub fn law(&self) -> Option<&LeaderLaw<N>> {
        self.law.as_ref()
    }

    /// A new session: the scheme's law starts its channel again
    /// ([`LeaderLaw::new_session`]).
    pub fn new_session(&mut self) {
        if let Some(law) = self.law.as_mut() {
            law.new_session();
        }
    }

    /// A packet from the follower, for the scheme's law (every one that
    /// arrives, in arrival order).
    pub fn receive(&mut self, packet: &Uplink<N>) {
        if let Some(law) = self.law.as_mut() {
            law.receive(packet);
        }
    }

    /// One control period under the scheme's law: read → check (own
    /// sensors and the follower's reaction torque) → the law (eq 38 under
    /// `tsmcspo-impedance`) → check → write. Returns the tick and the packet
    /// for the follower (index 0, which no receiver holds, when faulted or
    /// without a law). A passivity-observer streak past its limit is a
    /// fault ([`Fault::Passivity`]). The law steps `dt` (s); the observer
    /// integrates the true time since the previous tick, `elapsed` (s), but
    /// never less than `dt` (as [`tick_timed`](Self::tick_timed)).
    pub fn step(
        &mut self,
        hw: &mut impl LeaderHardware<N>,
        dt: f64,
        elapsed: f64,
    ) -> (LeaderTick<N>, Downlink<N>) {
        let positions = hw.read();
        let result = match (self.fault, self.law.is_some()) {
            (Some(f), _) => Err(f),
            (None, false) => Err(Fault::NonFiniteCommand { joint: 0 }),
            (None, true) => self.compute_law(&positions, dt, elapsed.max(dt)),
        };
        let tick = self.finish(hw, positions, result);
        let packet = match (&tick.output, self.law.as_mut()) {
            (Some(o), Some(law)) => {
                let impedance = law.scheme() == Scheme::TsmcspoImpedance;
                law.packet(
                    &positions,
                    impedance.then_some(&o.velocity),
                    &o.operator_torque,
                    dt,
                )
            }
            _ => Downlink::at_rest(positions),
        };
        (tick, packet)
    }

    fn compute_law(
        &mut self,
        q: &JointVector<N>,
        dt: f64,
        step: f64,
    ) -> Result<LeaderOutput<N>, Fault> {
        let Some(law) = self.law.as_mut() else {
            return Err(Fault::NonFiniteCommand { joint: 0 });
        };
        if let Some(v) = law.observer().violation() {
            return Err(Fault::Passivity {
                energy: v.energy,
                ticks: v.ticks,
            });
        }
        self.limits.check_positions(q)?;
        self.limits.check_reaction(&law.held().reaction_torque)?;
        let out = if law.scheme() == Scheme::TsmcspoImpedance {
            let reaction = match law.command(q, &JointVector::zeros(), dt) {
                LeaderCommand::Impedance { reaction_torque } => reaction_torque,
                LeaderCommand::Torque(_) => JointVector::repeat(f64::NAN),
            };
            self.controller.step(q, &reaction, step)
        } else {
            self.controller
                .step_torque(q, step, |_, tau_h| match law.command(q, tau_h, dt) {
                    LeaderCommand::Torque(t) => t,
                    LeaderCommand::Impedance { .. } => JointVector::repeat(f64::NAN),
                })
        };
        if let Some(j) = (0..N).find(|&j| !out.torque[j].is_finite()) {
            return Err(Fault::NonFiniteCommand { joint: j });
        }
        Ok(out)
    }
}
