//! Building the stations of both sides from a configuration: the nominal
//! models the controllers believe, the gains, the ranges every variable must
//! respect. Used by `teleop sim` and by the daemons, so both run the same code.

use crate::config::{Checker, ConfigError, ObserverConfig, SimConfig};
use nalgebra::Vector3;
use teleop_control::follower::{FollowerController, FollowerModel};
use teleop_control::hydraulic::ForceLoop;
use teleop_control::impedance::TargetImpedance;
use teleop_control::leader::{LeaderController, LeaderModel};
use teleop_control::spo::SpoGains;
use teleop_control::station::{FollowerStation, JointLimits, LeaderStation};
use teleop_control::tsmc::TsmcGains;
use teleop_control::{presets, ControlError};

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
/// cylinders' travel (plus 2° for encoder and compliance), base ±200°.
pub fn joint_limits(cfg: &SimConfig, torque_max: f64) -> JointLimits<3> {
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
        f.safety.limits(),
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
