//! Building both sides from a configuration: the stations with the nominal
//! models the controllers believe (`[nominal]`), the gains and the ranges
//! every variable must respect; and the simulated plants, the true arm
//! (`[plant]` scaled by `[mismatch]`) with its wall and payload and the leader
//! device with the operator's hand. Used by `teleop sim` and by the daemons,
//! so both run the same code.

use crate::config::{Checker, ConfigError, ObserverConfig, SimConfig};
use crate::scenario::Scenario;
use nalgebra::Vector3;
use teleop_control::follower::{FollowerController, FollowerModel, LawChoice};
use teleop_control::hydraulic::ForceLoop;
use teleop_control::impedance::TargetImpedance;
use teleop_control::law::PdGains;
use teleop_control::leader::{LeaderController, LeaderModel};
use teleop_control::spo::SpoGains;
use teleop_control::station::{FollowerStation, JointLimits, LeaderStation};
use teleop_control::tsmc::TsmcGains;
use teleop_control::{presets, ControlError};
use teleop_sim::environment::with_point_mass;
use teleop_sim::{
    HydraulicArm, HydraulicArmParams, LeaderDevice, LeaderDeviceParams, Operator, Payload,
    ToolKinematics, Wall,
};

/// `[f64; 3]` as a vector.
pub fn v3(a: [f64; 3]) -> Vector3<f64> {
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
/// cylinders' travel as the nominal model knows it (plus 2° for encoder and
/// compliance), base ±200°.
pub fn joint_limits(cfg: &SimConfig, torque_max: f64) -> JointLimits<3> {
    let margin = 2f64.to_radians();
    let cyl = &cfg.nominal.cylinders;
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

/// The leader's target impedance from configuration.
pub fn target_impedance(cfg: &SimConfig) -> TargetImpedance<3> {
    let l = &cfg.leader;
    TargetImpedance {
        inertia: v3(l.target_inertia),
        damping: v3(l.target_damping),
        stiffness: v3(l.target_stiffness),
        force_gain: v3(l.force_gain),
    }
}

/// The follower station for a configuration, its nominal model (`[nominal]`)
/// linearised at the pose `q0` (rad): the diagonal of the nominal inertia
/// there, and nominal damping of bearing plus cylinder viscous friction
/// reflected through the moment arm. The force loops invert the nominal
/// cylinders; gravity compensation uses the nominal arm.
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
    let nominal = &cfg.nominal;
    let m0 = nominal.arm.mass_matrix(&q0);
    let mut damping = v3(nominal.joint_damping);
    for (i, cyl) in nominal.cylinders.iter().enumerate() {
        damping[i + 1] += cyl.viscous_friction * cyl.mount.moment_arm(q0[i + 1]).powi(2);
    }
    let model = FollowerModel {
        inertia: Vector3::new(m0[(0, 0)], m0[(1, 1)], m0[(2, 2)]),
        damping,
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
    let impedance = target_impedance(cfg);
    let cyl = &nominal.cylinders;
    let max_inertia = nominal.arm.max_diagonal_inertia(
        [cyl[0].joint_min, cyl[1].joint_min],
        [cyl[0].joint_max, cyl[1].joint_max],
    );
    impedance
        .check_reflected_inertia(&max_inertia, f.inertia_uncertainty)
        .map_err(|e| control_error(&c, "leader.target_inertia", e))?;
    let law = LawChoice {
        controller: f.controller,
        estimator: f.estimator,
        pd: PdGains {
            bandwidth: v3(f.pd.bandwidth),
            damping_ratio: f.pd.damping_ratio,
        },
    };
    let controller = FollowerController::new(model, impedance, f.feedforward, spo, tsmc, dt)
        .and_then(|c| c.with_law(law))
        .map_err(|e| control_error(&c, "follower", e))?;
    let force_loops = nominal.cylinders.map(|nominal| ForceLoop {
        nominal,
        bandwidth: f.force_loop_bandwidth,
    });
    // τ̂_h received from the leader must stay within what a hand can apply.
    Ok(FollowerStation::new(
        controller,
        nominal.arm,
        force_loops,
        joint_limits(cfg, 500.0),
        f.safety.limits(),
    ))
}

/// The leader station for a configuration: nominal inertia and damping of
/// the device from `[nominal]`.
///
/// # Errors
/// [`ConfigError`] if gains are unstable or a parameter is out of range.
pub fn leader_station(cfg: &SimConfig, file: &str) -> Result<LeaderStation<3>, ConfigError> {
    let c = Checker { file };
    let model = LeaderModel {
        inertia: v3(cfg.nominal.leader_inertia),
        damping: v3(cfg.nominal.leader_damping),
        torque_limit: v3(cfg.leader_device.torque_limit),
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

/// The true arm's parameters: `[plant]` scaled by `[mismatch]`, with its
/// constant payload at the tool.
pub fn true_arm(cfg: &SimConfig) -> HydraulicArmParams {
    let m = &cfg.mismatch;
    let mut p = cfg
        .plant
        .scaled(m.inertia, m.damping, m.bulk_modulus, m.flow_gain);
    p.arm = with_point_mass(&p.arm, m.payload_kg, p.tool_length);
    p
}

/// The true leader device: `[leader_device]` scaled by `[mismatch]`.
pub fn true_leader_device(cfg: &SimConfig) -> LeaderDeviceParams {
    let m = &cfg.mismatch;
    let mut d = cfg.leader_device;
    d.inertia = d.inertia.map(|j| j * (1.0 + m.inertia));
    d.damping = d.damping.map(|b| b * (1.0 + m.damping));
    d
}

/// The wall of a contact scenario: a plane through the tool point at the
/// scenario's base and link-2 start angles and the end effector at
/// `environment.position_deg`, facing the tool's motion there, tilted by
/// `environment.tilt_deg` out of the arm's plane.
pub fn wall(cfg: &SimConfig, scenario: &Scenario) -> Option<Wall> {
    let e = &cfg.environment;
    scenario.contact.then(|| {
        let p = &cfg.plant;
        let kin = ToolKinematics {
            link2_length: p.arm.link2_length,
            tool_length: p.tool_length,
        };
        let q = Vector3::new(
            scenario.start[0],
            scenario.start[1],
            e.position_deg.to_radians(),
        );
        let (stiffness, damping) = e.contact();
        Wall::facing_tool(
            &kin,
            &q,
            e.tilt_deg.to_radians(),
            stiffness,
            damping,
            e.friction,
        )
    })
}

/// The simulated follower arm of a scenario, at rest at `start` (rad), amplifiers off.
pub fn follower_plant(cfg: &SimConfig, scenario: &Scenario, start: Vector3<f64>) -> HydraulicArm {
    let arm = HydraulicArm::new(
        true_arm(cfg),
        wall(cfg, scenario),
        start,
        cfg.run.seed.wrapping_add(1),
    );
    match scenario.payload {
        Some((pick_up, put_down)) => arm.with_payload(Payload {
            mass: cfg.environment.payload_kg,
            pick_up,
            put_down,
        }),
        None => arm,
    }
}

/// The operator's hand playing a scenario's script.
pub fn operator(cfg: &SimConfig, scenario: &Scenario) -> Operator {
    let o = &cfg.operator;
    Operator {
        reflex_delay: o.reflex_delay_ms * 1e-3,
        reflex_share: o.reflex_share,
        tremor: Vector3::repeat(o.tremor_deg.to_radians()),
        tremor_hz: o.tremor_hz,
        ..Operator::new(v3(o.stiffness), v3(o.damping), scenario.trajectory.clone())
    }
}

/// The simulated leader device of a scenario with the operator's hand on
/// it, at rest at `start` (rad), amplifiers off.
pub fn leader_plant(cfg: &SimConfig, scenario: &Scenario, start: Vector3<f64>) -> LeaderDevice {
    LeaderDevice::new(
        true_leader_device(cfg),
        operator(cfg, scenario),
        start,
        cfg.period(),
        cfg.run.seed,
    )
}
