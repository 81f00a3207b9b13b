//! The leader in real time: the impedance station and the simulated leader
//! device with the operator's hand, or a driver's.

use super::{packets, passivity};
use crate::assemble::{leader_station, v3};
use crate::bridge::{Joints, Partner, Truth};
use crate::config::{ConfigError, GainBounds, SimConfig};
use crate::hardware::{self, advance, LeaderBackend};
use crate::node::{Mode, Side, TickInput};
use crate::scenario::Scenario;
use nalgebra::Vector3;
use teleop_control::align::HoldSpring;
use teleop_control::station::{LeaderHardware, LeaderStation};
use teleop_control::ControlError;
use teleop_protocol::message::{FollowerState, Gains, LeaderState};
use teleop_protocol::safety::{HardwareFault, Refused, Side as SafetySide};

/// The leader: impedance station and simulated leader device with the operator's hand.
pub struct LeaderSim {
    station: LeaderStation<3>,
    period: f64,
    /// The soft spring of the alignment phase, and the pose it holds.
    spring: HoldSpring<3>,
    anchor: Option<Vector3<f64>>,
    device: LeaderBackend,
    inertia: Vector3<f64>,
    /// `[gains]` and the configured `[leader]` gains.
    gains: (GainBounds, Gains),
    joints: Joints,
    truth: Truth,
}

impl LeaderSim {
    /// Build from configuration and the scenario the operator plays.
    ///
    /// # Errors
    /// [`ConfigError`] for unstable gains or bad parameters.
    pub fn new(cfg: &SimConfig, scenario: &Scenario, file: &str) -> Result<Self, ConfigError> {
        // Where the scheme's law starts: where the script stands at its
        // start time (the simulated device starts there too).
        let start = scenario
            .trajectory
            .sample(cfg.leader_daemon.script_start_s)
            .0;
        let device = if cfg.leader_daemon.backend == "external" {
            LeaderBackend::External(Box::new(hardware::open_external(cfg, true, file)?))
        } else {
            LeaderBackend::Sim(Box::new(hardware::sim_leader(cfg, scenario)))
        };
        Ok(Self {
            station: leader_station(cfg, start, file)?,
            period: cfg.period(),
            spring: cfg.alignment.spring(),
            anchor: None,
            device,
            inertia: v3(cfg.nominal.leader_inertia),
            gains: crate::gains::bounds(cfg),
            joints: Joints::default(),
            truth: Truth::default(),
        })
    }
}

impl Side for LeaderSim {
    type Local = LeaderState;
    type Remote = FollowerState;
    const SIDE: SafetySide = SafetySide::Leader;

    fn partner_flags(r: &FollowerState) -> (bool, bool) {
        (r.amplifiers, r.read)
    }

    fn echo(r: &FollowerState) -> Option<(u64, u64)> {
        crate::link::WireState::echo_us(r)
    }

    fn sent_us(r: &FollowerState) -> Option<u64> {
        Some(crate::link::WireState::time_us(r))
    }

    fn set_amplifiers(&mut self, on: bool) {
        self.device.set_amplifiers(on);
    }

    fn set_teleoperation(&mut self, on: bool) {
        if on {
            self.station.clear_fault();
        }
        self.device.run_script(on);
    }

    fn new_session(&mut self) {
        self.station.new_session();
    }

    fn check_read(&self, _: Option<&FollowerState>) -> Result<(), Refused> {
        Ok(())
    }

    fn gains(&self) -> Option<(GainBounds, Gains)> {
        Some(self.gains)
    }

    fn set_gains(&mut self, g: &Gains) -> Result<(), ControlError> {
        self.station.set_impedance(crate::gains::impedance(g))
    }

    fn poll_hardware(&mut self) -> Result<(), HardwareFault> {
        self.device.poll()
    }

    fn tick(
        &mut self,
        remote: Option<&FollowerState>,
        t: TickInput,
    ) -> Result<LeaderState, teleop_control::station::Fault> {
        let (amplifiers, read) = t.flags;
        let (now_us, dt, elapsed) = (t.now_us, t.dt, t.elapsed);
        let device = &mut self.device;
        advance(t.elapsed, self.period, |h| device.step(h));
        // The leader's motors hold nothing: its controlled stop is category 0.
        let teleoperating = t.mode == Mode::Teleoperate;
        let mut state = LeaderState {
            time_us: now_us,
            echo_time_us: remote.map_or(0, |r| r.time_us),
            echo_delay_us: 0,
            positions: [0.0; 3],
            velocities: [0.0; 3],
            operator_torque: [0.0; 3],
            amplifiers,
            read,
            scheme: teleop_protocol::SchemeData::default(),
        };
        if t.mode != Mode::Align {
            self.anchor = None;
        }
        let result = if t.mode == Mode::Align {
            // The spring holds the pose of the first aligning tick; a new
            // phase is an operator's Read: the observer starts afresh.
            if self.anchor.is_none() {
                self.station.clear_fault();
            }
            let here = Vector3::from(self.joints.positions);
            let anchor = *self.anchor.get_or_insert(here);
            let t = self
                .station
                .hold(&mut self.device, &self.spring, &anchor, dt, elapsed);
            state.positions = t.positions.into();
            self.joints.command = t.torque.into();
            match (t.output, t.fault) {
                (Some(o), _) => {
                    state.velocities = o.velocity.into();
                    state.operator_torque = o.operator_torque.into();
                    self.joints.estimated_torque = state.operator_torque;
                    self.joints.velocities = o.estimate.velocity.into();
                    Ok(())
                }
                (None, f) => {
                    Err(f.unwrap_or(teleop_control::station::Fault::NonFiniteCommand { joint: 0 }))
                }
            }
        } else if teleoperating {
            if let Some(r) = remote {
                self.station.receive(&packets::uplink(r));
            }
            let (t, down) = self.station.step(&mut self.device, dt, elapsed);
            state.positions = t.positions.into();
            state.scheme = packets::leader_data(&down);
            self.joints.command = t.torque.into();
            match (t.output, t.fault) {
                (Some(o), _) => {
                    state.velocities = down.velocity.into();
                    state.operator_torque = o.operator_torque.into();
                    self.joints.estimated_torque = state.operator_torque;
                    self.joints.velocities = o.estimate.velocity.into();
                    self.joints.perturbation = o.estimate.perturbation.into();
                    self.joints.perturbation_torque =
                        self.inertia.component_mul(&o.estimate.perturbation).into();
                    self.truth.perturbation_torque = self.joints.perturbation_torque;
                    Ok(())
                }
                (None, f) => {
                    Err(f.unwrap_or(teleop_control::station::Fault::NonFiniteCommand { joint: 0 }))
                }
            }
        } else {
            state.positions = self.device.read().into();
            self.device.write(&Vector3::zeros());
            self.joints.command = [0.0; 3];
            Ok(())
        };
        self.joints.positions = state.positions;
        self.joints.passivity =
            passivity(self.station.law().map(|l| (l.observer(), l.port_energy())));
        self.joints.following_error = match remote {
            Some(r) => [0, 1, 2].map(|j| state.positions[j] - r.positions[j]),
            None => [0.0; 3],
        };
        self.joints.partner = remote.map(|r| Partner {
            positions: r.positions,
            estimated_torque: r.reaction_torque,
            amplifiers: r.amplifiers,
            read: r.read,
        });
        self.truth.time_us = now_us;
        self.truth.teleoperating = teleoperating;
        if let Some((q, tau_h, script)) = self.device.truth() {
            self.truth.positions = q.into();
            self.truth.tau_h = tau_h.into();
            self.truth.script_time_s = script;
        }
        result.map(|()| state)
    }

    fn emergency_stop(&mut self) {
        self.device.write(&Vector3::zeros());
        self.device.set_amplifiers(false);
    }

    fn joints(&self) -> Joints {
        self.joints
    }

    fn truth(&self) -> Option<Truth> {
        self.device.truth().map(|_| self.truth)
    }
}
