//! The follower in real time: the TSMCSPO station and the simulated
//! hydraulic arm with its environment, or a driver's.

use super::{packets, passivity};
use crate::assemble::follower_station;
use crate::bridge::{Joints, Partner, Truth};
use crate::config::{ConfigError, GainBounds, SimConfig};
use crate::hardware::{self, advance, FollowerBackend};
use crate::node::{Mode, Side, TickInput};
use crate::scenario::Scenario;
use nalgebra::Vector3;
use teleop_control::align::FollowerAlignment;
use teleop_control::follower;
use teleop_control::station::{FollowerActuation, FollowerHardware, FollowerStation};
use teleop_control::ControlError;
use teleop_protocol::message::{FollowerState, Gains, LeaderState};
use teleop_protocol::safety::{HardwareFault, Refused, Side as SafetySide};
use teleop_sim::ft_sensor::ForceSensor;

/// The follower: TSMCSPO station and the simulated hydraulic arm with its environment.
pub struct FollowerSim {
    station: FollowerStation,
    period: f64,
    controlled_stop: std::time::Duration,
    hold: Option<Vector3<f64>>,
    arm: FollowerBackend,
    inertia: Vector3<f64>,
    /// `[gains]` and the configured `[leader]` gains.
    gains: (GainBounds, Gains),
    /// The alignment phase's path, and whether its last tick was aligned.
    alignment: FollowerAlignment<3>,
    aligning: bool,
    aligned: bool,
    /// The force/torque sensor (KFB only).
    sensor: Option<ForceSensor>,
    joints: Joints,
    truth: Truth,
}

impl FollowerSim {
    /// Build from configuration and the scenario (start pose, wall).
    ///
    /// # Errors
    /// [`ConfigError`] for unstable gains or bad parameters.
    pub fn new(cfg: &SimConfig, scenario: &Scenario, file: &str) -> Result<Self, ConfigError> {
        let start = hardware::sim_follower_start(cfg, scenario);
        let station = follower_station(cfg, start, file)?;
        let sensor = crate::assemble::force_sensor(cfg);
        Ok(Self {
            sensor,
            period: cfg.period(),
            controlled_stop: std::time::Duration::from_secs_f64(
                cfg.follower_daemon.controlled_stop_ms * 1e-3,
            ),
            hold: None,
            inertia: station.controller().model().inertia,
            gains: crate::gains::bounds(cfg),
            station,
            arm: if cfg.follower_daemon.backend == "external" {
                FollowerBackend::External(Box::new(hardware::open_external(cfg, false, file)?))
            } else {
                FollowerBackend::Sim(Box::new(hardware::sim_follower(cfg, scenario)))
            },
            alignment: FollowerAlignment::new(cfg.alignment.params()),
            aligning: false,
            aligned: false,
            joints: Joints::default(),
            truth: Truth::default(),
        })
    }
}

impl Side for FollowerSim {
    type Local = FollowerState;
    type Remote = LeaderState;
    const SIDE: SafetySide = SafetySide::Follower;

    fn partner_flags(r: &LeaderState) -> (bool, bool) {
        (r.amplifiers, r.read)
    }

    fn echo(r: &LeaderState) -> Option<(u64, u64)> {
        crate::link::WireState::echo_us(r)
    }

    fn sent_us(r: &LeaderState) -> Option<u64> {
        Some(crate::link::WireState::time_us(r))
    }

    fn set_amplifiers(&mut self, on: bool) {
        self.arm.set_amplifiers(on);
    }

    fn set_teleoperation(&mut self, on: bool) {
        match (on, self.aligned) {
            // Straight from the alignment, under control all along: keep
            // the observer's estimates (a reset drops the model error it
            // holds the arm against), restart the scheme's law.
            (true, true) => self.station.engage(),
            (true, false) => self.station.clear_fault(),
            (false, _) => {}
        }
        self.arm.set_teleoperating(on);
    }

    fn new_session(&mut self) {
        self.station.new_session();
    }

    fn poll_hardware(&mut self) -> Result<(), HardwareFault> {
        self.arm.poll()
    }

    fn aligned(&self) -> bool {
        self.aligned
    }

    fn gains(&self) -> Option<(GainBounds, Gains)> {
        Some(self.gains)
    }

    fn set_gains(&mut self, g: &Gains) -> Result<(), ControlError> {
        self.station.set_impedance(crate::gains::impedance(g))
    }

    fn check_read(&self, remote: Option<&LeaderState>) -> Result<(), Refused> {
        let Some(r) = remote else {
            return Err(Refused::LeaderNotReading);
        };
        // Any distance is aligned by the ramp (`Mode::Align`); a pose the
        // follower cannot reach is refused.
        let l = self.station.limits();
        match (0..3).find(|&j| {
            !(r.positions[j] >= l.position_min[j] && r.positions[j] <= l.position_max[j])
        }) {
            Some(j) => Err(Refused::OutOfReach { joint: j as u8 }),
            None => Ok(()),
        }
    }

    fn controlled_stop(&self) -> std::time::Duration {
        self.controlled_stop
    }

    fn tick(
        &mut self,
        remote: Option<&LeaderState>,
        t: TickInput,
    ) -> Result<FollowerState, teleop_control::station::Fault> {
        let (amplifiers, read) = t.flags;
        let (now_us, dt, elapsed) = (t.now_us, t.dt, t.elapsed);
        let arm = &mut self.arm;
        advance(t.elapsed, self.period, |h| arm.step(h));
        // Category-1 stop: hold the pose of the first held tick, at rest,
        // under TSMCSPO whatever the scheme.
        let hold = (t.mode == Mode::Hold).then(|| {
            let here = Vector3::from(self.joints.positions);
            let hold = *self.hold.get_or_insert(here);
            follower::LeaderState {
                position: hold,
                velocity: Vector3::zeros(),
                operator_torque: Vector3::zeros(),
            }
        });
        if t.mode != Mode::Hold {
            self.hold = None;
        }
        // A new alignment phase is an operator's Read: the observer starts
        // afresh, the path from where the arm is.
        let aligning = t.mode == Mode::Align && remote.is_some();
        if aligning && !self.aligning {
            self.station.clear_fault();
            self.alignment.reset();
        }
        self.aligning = aligning;
        self.aligned = false;
        self.station.set_holding(t.mode == Mode::Hold);
        let mut state = FollowerState {
            time_us: now_us,
            echo_time_us: remote.map_or(0, |r| r.time_us),
            echo_delay_us: 0,
            positions: [0.0; 3],
            perturbation: [0.0; 3],
            reaction_torque: [0.0; 3],
            amplifiers,
            read,
            scheme: teleop_protocol::SchemeData::default(),
        };
        let teleoperating = t.mode == Mode::Teleoperate;
        let tick = match (hold, t.mode, remote) {
            (Some(leader), ..) => {
                Some(self.station.tick_timed(&mut self.arm, &leader, dt, elapsed))
            }
            (None, Mode::Align, Some(r)) => {
                let leader = Vector3::from(r.positions);
                let (tick, aligned) =
                    self.station
                        .align(&mut self.arm, &mut self.alignment, &leader, dt, elapsed);
                self.aligned = aligned;
                Some(tick)
            }
            (None, Mode::Teleoperate, Some(r)) => {
                self.station.receive(&packets::downlink(r));
                // The simulated F/T sensor reads the simulator's contact
                // torque; a driver without ground truth has no sensor here.
                let contact = self.arm.truth().map(|(_, c)| c);
                let sensed = match (self.sensor.as_mut(), contact) {
                    (Some(s), Some(c)) => Some(s.read(&c, dt)),
                    _ => None,
                };
                let (tick, up) = self
                    .station
                    .step(&mut self.arm, sensed.as_ref(), dt, elapsed);
                state.scheme = packets::follower_data(&up);
                state.reaction_torque = up.reaction_torque.into();
                Some(tick)
            }
            _ => None,
        };
        let result = match tick {
            Some(t) => {
                state.positions = t.sensors.positions.into();
                self.joints.command = [0.0; 3];
                match (t.output, t.fault) {
                    (Some(o), _) => {
                        self.joints.command = o.torque.into();
                        state.perturbation = o.estimate.perturbation.into();
                        if state.scheme.index == 0 {
                            state.reaction_torque = o.reaction_torque.into();
                        }
                        self.joints.estimated_torque = o.reaction_torque.into();
                        self.joints.velocities = o.estimate.velocity.into();
                        self.joints.perturbation = o.estimate.perturbation.into();
                        self.joints.perturbation_torque =
                            self.inertia.component_mul(&o.estimate.perturbation).into();
                        self.truth.perturbation_torque = self.joints.perturbation_torque;
                        Ok(())
                    }
                    (None, f) => Err(
                        f.unwrap_or(teleop_control::station::Fault::NonFiniteCommand { joint: 0 })
                    ),
                }
            }
            None => {
                state.positions = self.arm.read().positions.into();
                self.arm.write(&FollowerActuation::SAFE);
                self.joints.command = [0.0; 3];
                Ok(())
            }
        };
        self.joints.passivity =
            passivity(self.station.law().map(|l| (l.observer(), l.port_energy())));
        self.joints.positions = state.positions;
        self.joints.following_error = match remote {
            Some(r) => [0, 1, 2].map(|j| state.positions[j] - r.positions[j]),
            None => [0.0; 3],
        };
        self.joints.partner = remote.map(|r| Partner {
            positions: r.positions,
            estimated_torque: r.operator_torque,
            amplifiers: r.amplifiers,
            read: r.read,
        });
        self.truth.time_us = now_us;
        self.truth.teleoperating = teleoperating;
        self.truth.tau_e_hat = state.reaction_torque;
        if let Some((q, tau_e)) = self.arm.truth() {
            self.truth.positions = q.into();
            self.truth.tau_e = tau_e.into();
        }
        result.map(|()| state)
    }

    fn emergency_stop(&mut self) {
        self.arm.write(&FollowerActuation::SAFE);
        self.arm.set_amplifiers(false);
    }

    fn joints(&self) -> Joints {
        self.joints
    }

    fn truth(&self) -> Option<Truth> {
        self.arm.truth().map(|_| self.truth)
    }
}
