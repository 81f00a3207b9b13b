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

use crate::config::{Checker, ConfigError, ObserverConfig, SimConfig};
use crate::report::{ContactMetrics, JointMetrics, MismatchReport, Report};
use crate::scenario::Scenario;
use crate::series::Series;
use nalgebra::Vector3;
use std::time::Instant;
use teleop_control::follower::{FollowerController, FollowerModel, LeaderState};
use teleop_control::hydraulic::ForceLoop;
use teleop_control::impedance::TargetImpedance;
use teleop_control::leader::{LeaderController, LeaderModel};
use teleop_control::spo::SpoGains;
use teleop_control::station::{Fault, FollowerStation, JointLimits, LeaderStation};
use teleop_control::tsmc::TsmcGains;
use teleop_control::{presets, ControlError};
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

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::from(a)
}

/// Observer gains from configuration: preset, explicit (stability-checked) or
/// designed from `λd` by eq 34.
///
/// # Errors
/// [`ConfigError::Invalid`] naming the key if the gains are unstable.
pub(crate) fn observer_gains(
    c: &Checker<'_>,
    key: &str,
    o: &ObserverConfig,
    dt: f64,
) -> Result<SpoGains<3>, ConfigError> {
    let eps0 = v3(o.eps0_deg.map(f64::to_radians));
    let gains = match (&o.preset, o.k1, o.k2, o.alpha3) {
        (Some(p), ..) => presets::table1(p == "table1-literal", dt),
        (None, Some(k1), Some(k2), Some(a3)) => {
            SpoGains::explicit(v3(k1), v3(k2), eps0, v3(a3), dt)
        }
        _ => SpoGains::from_pole(v3(o.lambda_d), eps0, dt),
    };
    gains.map_err(|e| c.invalid(key, e.to_string()))
}

fn control_error(c: &Checker<'_>, section: &str, e: ControlError) -> ConfigError {
    c.invalid(section, e.to_string())
}

/// Ranges every variable must respect (000 §4.1): pitch joints within their
/// cylinders' travel (plus 2° for encoder and compliance), base ±200°.
fn joint_limits(cfg: &SimConfig, torque_max: f64) -> JointLimits<3> {
    let margin = 2f64.to_radians();
    let cyl = &cfg.plant.cylinders;
    JointLimits {
        position_min: Vector3::new(
            -200f64.to_radians(),
            cyl[0].joint_min - margin,
            cyl[1].joint_min - margin,
        ),
        position_max: Vector3::new(
            200f64.to_radians(),
            cyl[0].joint_max + margin,
            cyl[1].joint_max + margin,
        ),
        velocity_max: Vector3::repeat(5.0),
        torque_max: Vector3::repeat(torque_max),
    }
}

fn target_impedance(cfg: &SimConfig) -> TargetImpedance<3> {
    let l = &cfg.leader;
    TargetImpedance {
        inertia: v3(l.target_inertia),
        damping: v3(l.target_damping),
        stiffness: v3(l.target_stiffness),
        force_gain: v3(l.force_gain),
    }
}

/// The follower station for a configuration, its nominal model linearised at
/// the pose `q0` (rad): nominal masses are the plant's divided by
/// `1 + mismatch.inertia`, nominal damping (bearing plus cylinder viscous
/// friction reflected through the moment arm) divided by `1 + mismatch.damping`,
/// and the force loops see the bulk modulus divided by `1 + mismatch.bulk_modulus`.
///
/// # Errors
/// [`ConfigError`] if gains are unstable or a derived parameter is out of range.
pub fn follower_station(
    cfg: &SimConfig,
    q0: Vector3<f64>,
    file: &str,
) -> Result<FollowerStation, ConfigError> {
    let c = Checker { file };
    let dt = cfg.period();
    let mm = &cfg.mismatch;
    let plant = &cfg.plant;
    let nominal_arm = plant.arm.scaled_mass(1.0 / (1.0 + mm.inertia));
    let m0 = nominal_arm.mass_matrix(&q0);
    let mut damping = v3(plant.joint_damping);
    for (i, cyl) in plant.cylinders.iter().enumerate() {
        damping[i + 1] += cyl.viscous_friction * cyl.mount.moment_arm(q0[i + 1]).powi(2);
    }
    let model = FollowerModel {
        inertia: Vector3::new(m0[(0, 0)], m0[(1, 1)], m0[(2, 2)]),
        damping: damping / (1.0 + mm.damping),
        torque_limit: v3(cfg.follower.torque_limit),
    };
    let f = &cfg.follower;
    let tsmc = TsmcGains {
        beta: v3(f.beta),
        r: v3(f.r),
        delta: v3(f.delta_deg.map(f64::to_radians)),
        eta3: v3(f.eta3),
        gamma: v3(f.gamma),
        boundary_layer: v3(f.boundary_layer_deg_s.map(f64::to_radians)),
    };
    let spo = observer_gains(&c, "follower.observer", &f.observer, dt)?;
    let controller =
        FollowerController::new(model, target_impedance(cfg), f.feedforward, spo, tsmc, dt)
            .map_err(|e| control_error(&c, "follower", e))?;
    let force_loops = plant.cylinders.map(|cyl| {
        let mut nominal = cyl;
        nominal.bulk_modulus /= 1.0 + mm.bulk_modulus;
        ForceLoop {
            nominal,
            bandwidth: f.force_loop_bandwidth,
        }
    });
    // τ̂_h received from the leader must stay within what a hand can apply.
    Ok(FollowerStation::new(
        controller,
        nominal_arm,
        force_loops,
        joint_limits(cfg, 500.0),
    ))
}

/// The leader station for a configuration: nominal inertia and damping of the
/// device divided by `1 + mismatch`.
///
/// # Errors
/// [`ConfigError`] if gains are unstable or a parameter is out of range.
pub fn leader_station(cfg: &SimConfig, file: &str) -> Result<LeaderStation<3>, ConfigError> {
    let c = Checker { file };
    let d = &cfg.leader_device;
    let mm = &cfg.mismatch;
    let model = LeaderModel {
        inertia: v3(d.inertia) / (1.0 + mm.inertia),
        damping: v3(d.damping) / (1.0 + mm.damping),
        torque_limit: v3(d.torque_limit),
    };
    let spo = observer_gains(&c, "leader.observer", &cfg.leader.observer, cfg.period())?;
    let ctl = LeaderController::new(model, target_impedance(cfg), spo)
        .map_err(|e| control_error(&c, "leader", e))?;
    // τ̂_e received from the follower: within what the arm can exert.
    let max = cfg
        .follower
        .torque_limit
        .iter()
        .fold(0.0f64, |a, &b| a.max(b));
    Ok(LeaderStation::new(ctl, joint_limits(cfg, 2.0 * max)))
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
