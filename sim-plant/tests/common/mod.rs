//! Shared set-up of the 6-DOF closed-loop tests: the CRS A465 over a table,
//! its nominal model, and the measures.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use teleop_control::cartesian::identify::fit_friction;
use teleop_control::cartesian::slave::{CrsGains, CrsNominal, CrsTsmcspo, JointReference};
use teleop_control::kinematics::crs_a465::{self, Joints};
use teleop_control::kinematics::dls::Damping;
use teleop_control::kinematics::multirate::CrsJacobian;
use teleop_sim::crs_a465::CrsA465;
use teleop_sim::crs_a465::CrsA465Params;

/// Control period (s).
pub const DT: f64 = 1e-3;

/// Height of the table top (m).
pub const TABLE: f64 = 0.15;

/// The tool pointing straight down at `(x, y, z)` (m).
pub fn down_at(x: f64, y: f64, z: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    )
}

/// The start pose: the tool pointing down 45 cm in front of the base, 10 cm
/// above the table.
pub fn start_pose() -> Isometry3<f64> {
    down_at(0.45, 0.0, TABLE + 0.10)
}

/// The joints of the start pose (elbow up, the solution nearest a folded
/// arm).
pub fn start_joints() -> Joints {
    let guess = Joints::from([0.0, 0.5, 0.5, 0.0, 1.0, 0.0]);
    let s = crs_a465::inverse(&start_pose(), &guess);
    let i = crs_a465::select(&s, &guess).expect("the start pose is reachable");
    s[i].q
}

/// The nominal model from the identified parameters (masses ±10-12 %,
/// centres of mass 8 %, friction 30 % low: not the simulator's truth).
pub fn nominal(truth: &CrsA465Params) -> CrsNominal {
    let id = truth.identified();
    CrsNominal {
        rigid: id.rigid(),
        reflected_rotor: id.rotor_inertia * id.gear_ratio * id.gear_ratio,
        viscous: id.viscous,
        coulomb: id.coulomb,
        torque_limit: id.torque_limit,
        gravity_correction: [Joints::zeros(); 3],
    }
}

/// The TSMCSPO law on the model `nominal`, starting at `q0`.
pub fn law(nominal: CrsNominal, q0: &Joints) -> CrsTsmcspo {
    CrsTsmcspo::new(nominal, CrsGains::standard(DT).unwrap(), q0, DT).unwrap()
}

/// Root mean square of the norms of `errors`.
pub fn rms(errors: &[f64]) -> f64 {
    (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt()
}

/// The identified nominal model with its friction, and with `gravity` its
/// local gravity correction, fitted from a slow sweep of each joint in turn
/// (±0.1 rad at up to 0.3 rad/s around the start joints, the rest held),
/// from the encoders, the observer's velocity and the drives' applied torque
/// only ([`fit_friction`]).
pub fn swept(truth: &CrsA465Params, gravity: bool) -> CrsNominal {
    let mut n = nominal(truth);
    let q0 = start_joints();
    let damping = Damping {
        threshold: 0.02,
        max: 0.05,
    };
    let (amplitude, w) = (0.1, 3.0);
    for j in 0..6 {
        let mut arm = CrsA465::new(*truth, q0);
        arm.set_amplifiers(true);
        let mut law = law(nominal(truth), &q0);
        let mut samples = Vec::new();
        for k in 0..5000 {
            let t = k as f64 * DT;
            let theta = arm.encoders();
            let jac = CrsJacobian::at(&theta, &damping);
            let (mut qd, mut qdd) = (q0, Joints::zeros());
            let mut vd = Joints::zeros();
            qd[j] += amplitude * (w * t).sin();
            vd[j] = amplitude * w * (w * t).cos();
            qdd[j] = -amplitude * w * w * (w * t).sin();
            let reference = JointReference {
                position: qd,
                velocity: vd,
            };
            let out = law.step(&theta, &reference, &arm.applied_torque(), &jac, DT);
            arm.step(&out.torque, DT, 2, |_, _| nalgebra::SVector::zeros());
            if t > 0.8 {
                let model = n.rigid.inverse_dynamics(&theta, &out.velocity, &qdd, 1.0)[j]
                    + n.reflected_rotor * qdd[j];
                samples.push((theta[j], out.velocity[j], arm.applied_torque()[j] - model));
            }
        }
        let fit = fit_friction(samples.iter().copied(), 0.05).expect("the sweep moves both ways");
        n.coulomb[j] = fit.coulomb;
        n.viscous[j] = fit.viscous;
        if gravity {
            n.gravity_correction[0][j] = fit.offset;
            n.gravity_correction[1][j] = fit.slope;
            n.gravity_correction[2][j] = fit.mean;
        }
    }
    n
}
