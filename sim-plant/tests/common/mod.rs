//! Shared set-up of the 6-DOF closed-loop tests: the CRS A465 over a table,
//! its nominal model, and the measures.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use teleop_control::cartesian::slave::{CrsGains, CrsNominal, CrsTsmcspo};
use teleop_control::kinematics::crs_a465::{self, Joints};
use teleop_control::kinematics::dls::Damping;
use teleop_sim::crs_a465::CrsA465Params;
use teleop_sim::crs_identify;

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
/// around the start joints ([`crs_identify::swept`]).
pub fn swept(truth: &CrsA465Params, gravity: bool) -> CrsNominal {
    let sweep = crs_identify::Sweep {
        q0: start_joints(),
        dt: DT,
        damping: Damping {
            threshold: 0.02,
            max: 0.05,
        },
        gravity,
    };
    crs_identify::swept(truth, &sweep).expect("the sweep moves both ways")
}
