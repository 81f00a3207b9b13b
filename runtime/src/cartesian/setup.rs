//! Building the 6-DOF system from a configuration: the CRS A465's truth
//! (`teleop_sim::crs_a465`'s defaults) and, apart from it, the nominal model
//! the slave's law inverts; the two stations; the simulated plants with the
//! operator's script and the environment. `teleop sim` and the daemons both
//! build here, so both run the same code.

use super::plant::{Environment, MasterPlant, SlavePlant};
use super::scenario::{CartesianScenario, Surface};
use super::station::{
    MasterLimits, MasterStation, SlaveJoints, SlaveLimits, SlaveRecipe, SlaveStation,
};
use crate::config::{ConfigError, Identification, SimConfig};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use teleop_control::cartesian::follower::{FollowerParams, WrenchSource};
use teleop_control::cartesian::identify::fit_friction;
use teleop_control::cartesian::leader::{CartesianLeader, LeaderParams};
use teleop_control::cartesian::slave::{CrsGains, CrsNominal, CrsTsmcspo, JointReference};
use teleop_control::cartesian::Twist;
use teleop_control::clutch::ClutchParams;
use teleop_control::kinematics::crs_a465;
use teleop_control::kinematics::multirate::CrsJacobian;
use teleop_sim::cartesian_env::{BoxLid, StiffSurface};
use teleop_sim::crs_a465::{CrsA465, CrsA465Params};
use teleop_sim::pantograph_device::{CartesianHand, PantographDevice, PantographDeviceParams};

/// Distance of the tool's start in front of the base (m).
const REACH: f64 = 0.45;

fn invalid(file: &str, key: &str, message: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        file: file.into(),
        key: key.into(),
        message: message.into(),
    }
}

/// The tool pointing straight down at `(x, y, z)` (m).
pub fn down_at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    )
}

/// The slave's start joints for `scenario`: the tool pointing down 45 cm in
/// front of the base and `clearance` above the surface, elbow up (the
/// feasible solution nearest a folded arm).
///
/// # Errors
/// [`ConfigError::Invalid`] naming `cartesian.surface_height_m` if that
/// pose is out of reach.
pub fn slave_start(
    cfg: &SimConfig,
    scenario: &CartesianScenario,
    file: &str,
) -> Result<SlaveJoints, ConfigError> {
    let z = cfg.cartesian.surface_height_m + scenario.clearance;
    let guess = SlaveJoints::from([0.0, 0.5, 0.5, 0.0, 1.0, 0.0]);
    let s = crs_a465::inverse(&down_at(REACH, 0.0, z), &guess);
    crs_a465::select(&s, &guess).map(|i| s[i].q).ok_or_else(|| {
        invalid(
            file,
            "cartesian.surface_height_m",
            format!("the start pose {z:.3} m high is out of the CRS A465's reach"),
        )
    })
}

/// The true arm: `teleop_sim::crs_a465`'s plausible A465 (link masses and
/// inertias are not in 001: ERRATA 4).
pub fn truth() -> CrsA465Params {
    CrsA465Params::default()
}

/// The nominal model from the identified parameters (masses ±10-12 %,
/// centres of mass 8 %, friction 30 % low: not the simulator's truth).
fn datasheet(truth: &CrsA465Params) -> CrsNominal {
    let id = truth.identified();
    CrsNominal {
        rigid: id.rigid(),
        reflected_rotor: id.rotor_inertia * id.gear_ratio * id.gear_ratio,
        viscous: id.viscous,
        coulomb: id.coulomb,
        torque_limit: id.torque_limit,
        gravity_correction: [SlaveJoints::zeros(); 3],
    }
}

/// The TSMCSPO law on `nominal` at period `dt` (s) from `q0` (rad).
fn law(nominal: CrsNominal, q0: &SlaveJoints, dt: f64) -> Result<CrsTsmcspo, String> {
    CrsGains::standard(dt)
        .and_then(|g| CrsTsmcspo::new(nominal, g, q0, dt))
        .map_err(|e| e.to_string())
}

/// The nominal model the slave's law inverts (`[cartesian] identification`).
/// Under `"sweep"`: each joint in turn swept ±0.1 rad at up to 0.3 rad/s
/// around `q0` for 5 s (simulated) on the true arm, the rest held by the
/// law, and its Coulomb and viscous friction and a local gravity correction
/// fitted from the encoders, the observer's velocity and the drives'
/// applied torque only ([`fit_friction`]), as `sim-plant/tests/common` does.
///
/// # Errors
/// A message if the gains are refused or a sweep did not move both ways.
pub fn nominal(
    cfg: &SimConfig,
    truth: &CrsA465Params,
    q0: &SlaveJoints,
) -> Result<CrsNominal, String> {
    let dt = cfg.period();
    let mut n = datasheet(truth);
    if cfg.cartesian.identification == Identification::Datasheet {
        return Ok(n);
    }
    let damping = FollowerParams::default().damping;
    let (amplitude, w) = (0.1, 3.0);
    let ticks = (5.0 / dt).round() as usize;
    for j in 0..6 {
        let mut arm = CrsA465::new(*truth, *q0);
        arm.set_amplifiers(true);
        let mut law = law(datasheet(truth), q0, dt)?;
        let mut samples = Vec::with_capacity(ticks);
        for k in 0..ticks {
            let t = k as f64 * dt;
            let theta = arm.encoders();
            let jac = CrsJacobian::at(&theta, &damping);
            let (mut qd, mut vd, mut qdd) = (*q0, SlaveJoints::zeros(), SlaveJoints::zeros());
            qd[j] += amplitude * (w * t).sin();
            vd[j] = amplitude * w * (w * t).cos();
            qdd[j] = -amplitude * w * w * (w * t).sin();
            let reference = JointReference {
                position: qd,
                velocity: vd,
            };
            let out = law.step(&theta, &reference, &arm.applied_torque(), &jac, dt);
            arm.step(&out.torque, dt, 2, |_, _| Twist::zeros());
            if t > 0.8 {
                let model = n.rigid.inverse_dynamics(&theta, &out.velocity, &qdd, 1.0)[j]
                    + n.reflected_rotor * qdd[j];
                samples.push((theta[j], out.velocity[j], arm.applied_torque()[j] - model));
            }
        }
        let fit = fit_friction(samples.iter().copied(), 0.05)
            .map_err(|e| format!("the identification sweep of joint {j}: {e}"))?;
        n.coulomb[j] = fit.coulomb;
        n.viscous[j] = fit.viscous;
        n.gravity_correction[0][j] = fit.offset;
        n.gravity_correction[1][j] = fit.slope;
        n.gravity_correction[2][j] = fit.mean;
    }
    Ok(n)
}

/// The slave station, its law starting at `q0` (rad).
///
/// # Errors
/// [`ConfigError::Invalid`] naming the key at fault.
pub fn slave_station(
    cfg: &SimConfig,
    q0: &SlaveJoints,
    file: &str,
) -> Result<SlaveStation, ConfigError> {
    let nominal =
        nominal(cfg, &truth(), q0).map_err(|m| invalid(file, "cartesian.identification", m))?;
    let dt = cfg.period();
    let gains =
        CrsGains::standard(dt).map_err(|e| invalid(file, "run.period_ms", e.to_string()))?;
    let params = FollowerParams {
        clutch: ClutchParams {
            scale: cfg.cartesian.motion_scale,
            ..ClutchParams::default()
        },
        source: WrenchSource::Estimate,
        ..FollowerParams::default()
    };
    let recipe = SlaveRecipe {
        params,
        nominal,
        gains,
        dt,
    };
    SlaveStation::new(
        recipe,
        q0,
        SlaveLimits::crs_a465(cfg.cartesian.max_following_error_m),
    )
    .map_err(|e| invalid(file, "cartesian.motion_scale", e.to_string()))
}

/// Largest |component| of a wrench the master accepts from the slave (N,
/// N·m): what the A465's drives can hold against at the tool, with margin.
pub const WRENCH_MAX: f64 = 2000.0;

/// The master station.
///
/// # Errors
/// [`ConfigError::Invalid`] naming the `[cartesian]` key at fault.
pub fn master_station(cfg: &SimConfig, file: &str) -> Result<MasterStation, ConfigError> {
    let c = &cfg.cartesian;
    let defaults = LeaderParams::default();
    let f = c.force_gain;
    let params = LeaderParams {
        force_gain: Twist::from([f[0], f[1], f[2], 0.0, 0.0, 0.0]),
        damping: (c.handle_damping, defaults.damping.1),
        ..defaults
    };
    let law = CartesianLeader::new(params)
        .map_err(|e| invalid(file, "cartesian.force_gain", e.to_string()))?;
    Ok(MasterStation::new(
        law,
        MasterLimits {
            wrench_max: WRENCH_MAX,
        },
    ))
}

/// The simulated arm at rest at `q0` (rad) in the scenario's environment,
/// amplifiers off.
pub fn slave_plant(cfg: &SimConfig, scenario: &CartesianScenario, q0: &SlaveJoints) -> SlavePlant {
    let h = cfg.cartesian.surface_height_m;
    let environment = match scenario.surface {
        Surface::Free => Environment::Free,
        Surface::BoxLid => Environment::BoxLid(BoxLid::new(h)),
        Surface::Table => Environment::Stiff(StiffSurface::table(h)),
    };
    SlavePlant::new(CrsA465::new(truth(), *q0), environment)
}

/// The simulated twin pantograph at its home with the relaxed hand playing
/// the scenario's script, amplifiers off.
///
/// # Errors
/// [`ConfigError::Invalid`] if the device's default geometry is refused.
pub fn master_plant(scenario: &CartesianScenario, file: &str) -> Result<MasterPlant, ConfigError> {
    let p = PantographDeviceParams::default();
    PantographDevice::new(
        p,
        CartesianHand::relaxed(scenario.script.clone()),
        p.geometry.home(),
    )
    .map(MasterPlant::new)
    .map_err(|e| invalid(file, "device", e.to_string()))
}
