//! The nominal CRS A465 model a follower's TSMCSPO inverts, as an integrator
//! would obtain it on this simulated arm: the identified masses
//! ([`CrsA465Params::identified`], ±10-12 % off the truth, centres of mass
//! 8 %, datasheet friction 30 % low) and, from a slow sweep of each joint in
//! turn, its Coulomb and viscous friction and a local gravity correction
//! fitted from the encoders, the observer's velocity and the drives' applied
//! torque only ([`fit_friction`]). One copy for the runtime's assembly
//! (`teleop_runtime::cartesian::setup`) and the closed-loop tests.

use crate::crs_a465::{CrsA465, CrsA465Params};
use teleop_control::cartesian::identify::fit_friction;
use teleop_control::cartesian::slave::{CrsGains, CrsNominal, CrsTsmcspo, JointReference};
use teleop_control::cartesian::Twist;
use teleop_control::kinematics::crs_a465::Joints;
use teleop_control::kinematics::dls::Damping;
use teleop_control::kinematics::multirate::CrsJacobian;

/// The nominal model from the identified parameters, datasheet friction,
/// no gravity correction.
pub fn datasheet(truth: &CrsA465Params) -> CrsNominal {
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

/// The sweep of [`swept`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sweep {
    /// The joints the sweep is centred on (rad).
    pub q0: Joints,
    /// Control period (s).
    pub dt: f64,
    /// Damping of the law's `J^{−T}` (the follower's).
    pub damping: Damping,
    /// Also fit the local gravity correction (else friction only).
    pub gravity: bool,
}

/// Amplitude (rad) and angular frequency (rad/s) of each joint's sweep:
/// ±0.1 rad at up to 0.3 rad/s.
const AMPLITUDE: f64 = 0.1;
const OMEGA: f64 = 3.0;
/// Simulated duration of each joint's sweep (s), and the settling time left
/// out of the fit (s).
const DURATION: f64 = 5.0;
const SETTLE: f64 = 0.8;

/// [`datasheet`] with each joint's friction (and, with `sweep.gravity`, its
/// local gravity correction) fitted from a sweep of that joint on the true
/// arm `truth` around `sweep.q0`, the others held by the law (5 s simulated
/// per joint).
///
/// # Errors
/// A message if the gains are refused or a sweep did not move both ways.
pub fn swept(truth: &CrsA465Params, sweep: &Sweep) -> Result<CrsNominal, String> {
    let Sweep {
        q0,
        dt,
        damping,
        gravity,
    } = *sweep;
    let mut n = datasheet(truth);
    let ticks = (DURATION / dt).round() as usize;
    for j in 0..6 {
        let mut arm = CrsA465::new(*truth, q0);
        arm.set_amplifiers(true);
        let mut law = CrsGains::standard(dt)
            .and_then(|g| CrsTsmcspo::new(datasheet(truth), g, &q0, dt))
            .map_err(|e| e.to_string())?;
        let mut samples = Vec::with_capacity(ticks);
        for k in 0..ticks {
            let t = k as f64 * dt;
            let theta = arm.encoders();
            let jac = CrsJacobian::at(&theta, &damping);
            let (mut qd, mut vd, mut qdd) = (q0, Joints::zeros(), Joints::zeros());
            qd[j] += AMPLITUDE * (OMEGA * t).sin();
            vd[j] = AMPLITUDE * OMEGA * (OMEGA * t).cos();
            qdd[j] = -AMPLITUDE * OMEGA * OMEGA * (OMEGA * t).sin();
            let reference = JointReference {
                position: qd,
                velocity: vd,
            };
            let out = law.step(&theta, &reference, &arm.applied_torque(), &jac, dt);
            arm.step(&out.torque, dt, 2, |_, _| Twist::zeros());
            if t > SETTLE {
                let model = n.rigid.inverse_dynamics(&theta, &out.velocity, &qdd, 1.0)[j]
                    + n.reflected_rotor * qdd[j];
                samples.push((theta[j], out.velocity[j], arm.applied_torque()[j] - model));
            }
        }
        let fit = fit_friction(samples.iter().copied(), 0.05)
            .map_err(|e| format!("the identification sweep of joint {j}: {e}"))?;
        n.coulomb[j] = fit.coulomb;
        n.viscous[j] = fit.viscous;
        if gravity {
            n.gravity_correction[0][j] = fit.offset;
            n.gravity_correction[1][j] = fit.slope;
            n.gravity_correction[2][j] = fit.mean;
        }
    }
    Ok(n)
}
