//! Lockstep simulation: operator + leader device + leader station + ideal link
//! + follower station + hydraulic arm + environment, stepped in simulated time.
//!
//! Per control tick `k` (period `dt`):
//! 1. the leader station reads the leader encoders and computes eq 38 with the
//!    follower's `τ̂_e` of tick `k − 1`;
//! 2. the ideal link hands the leader state of tick `k` to the follower
//!    station, which reads its encoders and pressures and commands motor and
//!    valves;
//! 3. metrics are taken on the true states, then both plants integrate over `dt`.
//!
//! The stations are the same per-tick code the daemons run.

use crate::config::{ConfigError, SimConfig};
use crate::report::{ContactMetrics, JointMetrics, MismatchReport, Report};
use crate::scenario::Scenario;
use crate::series::Series;
use nalgebra::Vector3;
use std::time::Instant;
use teleop_control::follower::LeaderState;
use teleop_control::station::{Fault, FollowerStation, LeaderStation};
use teleop_runtime::assemble::{follower_station, leader_station, target_impedance, v3};
use teleop_sim::operator::Operator;
use teleop_sim::{HydraulicArm, LeaderDevice, Wall};

/// Joint the contact scenarios' wall acts on (end effector).
pub const WALL_JOINT: usize = 2;

/// Everything a run needs, built from a validated configuration and a scenario.
pub struct Setup {
    leader: LeaderStation<3>,
    follower: FollowerStation,
    device: LeaderDevice,
    arm: HydraulicArm,
    dt: f64,
    leader_inertia: Vector3<f64>,
    follower_inertia: Vector3<f64>,
    target_stiffness: Vector3<f64>,
    force_gain: Vector3<f64>,
    mismatch: MismatchReport,
    tau_e_hat: Vector3<f64>,
}

/// A run that ended early.
#[derive(Debug, thiserror::Error)]
#[error("{side} station went to its safe state at t = {time:.3} s: {fault}")]
pub struct RunFault {
    /// `leader` or `follower`.
    pub side: &'static str,
    /// Simulated time (s).
    pub time: f64,
    /// Cause.
    pub fault: Fault,
}

impl Setup {
    /// Build stations and plants. `file` names the configuration in errors.
    ///
    /// # Errors
    /// [`ConfigError`] if gains are unstable or a derived parameter is out of range.
    pub fn new(cfg: &SimConfig, scenario: &Scenario, file: &str) -> Result<Self, ConfigError> {
        let q0 = scenario.start;
        let follower = follower_station(cfg, q0, file)?;
        let leader = leader_station(cfg, file)?;
        let follower_inertia = follower.controller().model().inertia;
        let leader_inertia = v3(cfg.leader_device.inertia) / (1.0 + cfg.mismatch.inertia);
        let impedance = target_impedance(cfg);
        let d = &cfg.leader_device;
        let plant = &cfg.plant;
        let mm = &cfg.mismatch;
        let operator = Operator {
            stiffness: v3(cfg.operator.stiffness),
            damping: v3(cfg.operator.damping),
            trajectory: scenario.trajectory.clone(),
        };
        let seed = cfg.run.seed;
        let mut device = LeaderDevice::new(*d, operator, q0, seed);
        let wall = scenario.contact.then(|| {
            let (stiffness, damping) = cfg.environment.contact();
            Wall {
                joint: WALL_JOINT,
                position: cfg.environment.position_deg.to_radians(),
                direction: 1.0,
                stiffness,
                damping,
            }
        });
        let mut arm = HydraulicArm::new(*plant, wall, q0, seed.wrapping_add(1));
        // `teleop sim` starts with the operator procedure done: link up,
        // amplifiers switched on, Read pressed on both sides.
        device.set_amplifiers(true);
        arm.set_amplifiers(true);
        Ok(Self {
            leader,
            follower,
            device,
            arm,
            dt: cfg.period(),
            leader_inertia,
            follower_inertia,
            target_stiffness: impedance.stiffness,
            force_gain: impedance.force_gain,
            tau_e_hat: Vector3::zeros(),
            mismatch: MismatchReport {
                inertia: mm.inertia,
                damping: mm.damping,
                bulk_modulus: mm.bulk_modulus,
                coulomb_unmodelled: true,
                encoder_counts_follower: plant.encoder.counts_per_rev,
            },
        })
    }

    /// Control period (s).
    pub fn period(&self) -> f64 {
        self.dt
    }

    /// One lockstep tick at simulated time `t` (s): leader station, ideal
    /// link, follower station, then both plants integrate over the period.
    /// Allocation-free.
    ///
    /// # Errors
    /// [`RunFault`] if a station went to its safe state.
    pub fn step(&mut self, t: f64) -> Result<TickSample, RunFault> {
        let fault = |side, f: Option<Fault>| RunFault {
            side,
            time: t,
            fault: f.unwrap_or(Fault::NonFiniteCommand { joint: 0 }),
        };
        let lt = self.leader.tick(&mut self.device, &self.tau_e_hat, self.dt);
        let lo = lt.output.ok_or_else(|| fault("leader", lt.fault))?;
        let state = LeaderState {
            position: lt.positions,
            velocity: lo.estimate.velocity,
            operator_torque: lo.operator_torque,
        };
        let ft = self.follower.tick(&mut self.arm, &state, self.dt);
        let fo = ft.output.ok_or_else(|| fault("follower", ft.fault))?;
        self.tau_e_hat = fo.reaction_torque;
        let sample = TickSample {
            leader: self.device.position(),
            follower: self.arm.position(),
            psi_leader: self.leader_inertia.component_mul(&lo.estimate.perturbation),
            psi_follower: self
                .follower_inertia
                .component_mul(&fo.estimate.perturbation),
            tau_e_hat: fo.reaction_torque,
            tau_e: self.arm.contact_torque(),
            tau_h: self.device.hand_torque(),
        };
        self.device.step(self.dt);
        self.arm.step(self.dt);
        Ok(sample)
    }

    /// Run `scenario` to its end; record a [`Series`] if `record`.
    ///
    /// # Errors
    /// [`RunFault`] if a station went to its safe state (the run stops there).
    pub fn run(
        mut self,
        scenario: &Scenario,
        record: bool,
    ) -> Result<(Report, Option<Series>), RunFault> {
        let ticks = (scenario.duration / self.dt).round() as usize;
        let mut series = record.then(|| Series::with_capacity(ticks + 1));
        let mut joints = [JointMetrics::default(); 3];
        let mut contact = ContactMetrics::default();
        let started = Instant::now();
        let w = WALL_JOINT;
        for k in 0..=ticks {
            let t = k as f64 * self.dt;
            let s = self.step(t)?;
            for (j, m) in joints.iter_mut().enumerate() {
                m.add(
                    t,
                    s.leader[j] - s.follower[j],
                    s.psi_leader[j],
                    s.psi_follower[j],
                );
            }
            let felt = s.tau_h[w] - self.target_stiffness[w] * s.leader[w];
            contact.add(
                t,
                s.tau_e[w],
                s.tau_e_hat[w],
                self.force_gain[w] * s.tau_e[w],
                felt,
            );
            if let Some(series) = series.as_mut() {
                let joint = |j: usize| {
                    [
                        s.leader[j],
                        s.follower[j],
                        s.psi_leader[j],
                        s.psi_follower[j],
                        s.tau_e_hat[j],
                        s.tau_e[j],
                        s.tau_h[j],
                    ]
                };
                series.push(t, &[joint(0), joint(1), joint(2)]);
            }
        }
        let wall = started.elapsed().as_secs_f64();
        let report = Report::new(
            scenario.name,
            ticks as f64 * self.dt,
            wall,
            &joints,
            scenario.contact.then_some((WALL_JOINT, &contact)),
            self.mismatch,
        );
        Ok((report, series))
    }
}

/// True and estimated quantities of one tick, taken before the plants move (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickSample {
    /// True leader angles (rad).
    pub leader: Vector3<f64>,
    /// True follower angles (rad).
    pub follower: Vector3<f64>,
    /// Leader perturbation estimate as torque `J_m ψ̂` (N·m).
    pub psi_leader: Vector3<f64>,
    /// Follower perturbation estimate as torque `J_n ψ̂` (N·m).
    pub psi_follower: Vector3<f64>,
    /// Estimated reaction torque (N·m).
    pub tau_e_hat: Vector3<f64>,
    /// True contact torque (N·m).
    pub tau_e: Vector3<f64>,
    /// Hand torque on the leader (N·m).
    pub tau_h: Vector3<f64>,
}
