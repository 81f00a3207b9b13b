//! The CRS A465 of 001 as a simulated plant: six revolute joints with the
//! geometry of Table 2.1, rigid-body dynamics by recursive Newton-Euler
//! ([`teleop_control::kinematics::rnea`]), 1:100 harmonic-drive transmissions
//! with their reflected rotor inertia, viscous and Coulomb joint friction,
//! torque limits, hard joint stops, and 1000-count motor encoders (100 000
//! counts per joint revolution, 001 §4.3). A tool wrench from a Cartesian
//! environment enters through `Jᵀ`.
//!
//! 001 gives no masses or inertias (issue 10). The defaults are a plausible
//! split of the A465's published mass of about 31 kg (arm without
//! controller) over its links, with centres of mass at mid-link and
//! slender-body inertias; the rotor inertia is that of a small servo motor
//! (2e-5 kg·m²). [`CrsA465Params::identified`] is the nominal model an
//! integrator would have, off by 10-20 % per parameter.

use crate::coulomb;
use crate::integrate::rk4;
use nalgebra::{Matrix3, SVector, Vector3};
use teleop_control::arm::GRAVITY;
use teleop_control::kinematics::crs_a465;
use teleop_control::kinematics::rnea::{LinkInertia, RigidChain};

/// Joint vector (rad, rad/s, N·m).
pub type Joints = SVector<f64, 6>;

/// Parameters of the simulated arm (SI, joint side unless named).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrsA465Params {
    /// Link mass properties.
    pub links: [LinkInertia; 6],
    /// Rotor inertia of each motor (kg·m², motor side).
    pub rotor_inertia: f64,
    /// Transmission ratio (motor turns per joint turn).
    pub gear_ratio: f64,
    /// Viscous friction (N·m·s/rad).
    pub viscous: Joints,
    /// Coulomb friction (N·m).
    pub coulomb: Joints,
    /// Largest joint torque the drives deliver (N·m).
    pub torque_limit: Joints,
    /// Motor encoder counts per motor revolution.
    pub encoder_counts: u32,
    /// Hard-stop stiffness (N·m/rad) and damping (N·m·s/rad) past the joint limits.
    pub stop: (f64, f64),
    /// Joint limits (rad).
    pub limits: (Joints, Joints),
}

fn rod(mass: f64, com: Vector3<f64>, length: f64) -> LinkInertia {
    let i = mass * length * length / 12.0;
    LinkInertia {
        mass,
        com,
        inertia: Matrix3::from_diagonal(&Vector3::new(i, i, 0.1 * i)),
    }
}

impl Default for CrsA465Params {
    fn default() -> Self {
        Self {
            links: [
                rod(9.0, Vector3::new(0.0, 0.12, 0.0), 0.33),
                rod(7.0, Vector3::new(-0.15, 0.0, 0.08), 0.30),
                rod(5.0, Vector3::new(0.0, 0.0, 0.03), 0.15),
                rod(4.0, Vector3::new(0.0, -0.15, 0.0), 0.33),
                rod(1.5, Vector3::new(0.0, 0.0, 0.02), 0.08),
                rod(0.5, Vector3::new(0.0, 0.0, -0.04), 0.08),
            ],
            rotor_inertia: 2e-5,
            gear_ratio: 100.0,
            viscous: Joints::from([3.0, 3.0, 2.0, 0.5, 0.5, 0.3]),
            coulomb: Joints::from([2.0, 2.0, 1.5, 0.4, 0.4, 0.2]),
            torque_limit: Joints::from([150.0, 150.0, 100.0, 30.0, 30.0, 20.0]),
            encoder_counts: 1000,
            stop: (2e4, 200.0),
            limits: crs_a465::limits(),
        }
    }
}

impl CrsA465Params {
    /// The nominal model an integrator would have identified: masses +12 %
    /// or −10 % link by link, centres of mass 8 % off, friction 30 % low.
    pub fn identified(&self) -> Self {
        let mut p = *self;
        for (i, l) in p.links.iter_mut().enumerate() {
            let k = if i % 2 == 0 { 1.12 } else { 0.90 };
            l.mass *= k;
            l.inertia *= k;
            l.com *= if i % 2 == 0 { 0.92 } else { 1.08 };
        }
        p.viscous *= 0.7;
        p.coulomb *= 0.7;
        p
    }

    /// The rigid-body model of these parameters.
    pub fn rigid(&self) -> RigidChain<6> {
        RigidChain {
            chain: crs_a465::chain(),
            links: self.links,
            gravity: Vector3::new(0.0, 0.0, -GRAVITY),
        }
    }

    /// Encoder resolution at the joint (rad per count).
    pub fn resolution(&self) -> f64 {
        std::f64::consts::TAU / (f64::from(self.encoder_counts) * self.gear_ratio)
    }
}

/// The simulated arm.
#[derive(Debug, Clone)]
pub struct CrsA465 {
    params: CrsA465Params,
    rigid: RigidChain<6>,
    q: Joints,
    qd: Joints,
    amplifiers: bool,
    applied: Joints,
}

impl CrsA465 {
    /// The arm at rest at `q` (rad), amplifiers off.
    pub fn new(params: CrsA465Params, q: Joints) -> Self {
        Self {
            rigid: params.rigid(),
            params,
            q,
            qd: Joints::zeros(),
            amplifiers: false,
            applied: Joints::zeros(),
        }
    }

    /// Power the drives; off, they give no torque.
    pub fn set_amplifiers(&mut self, on: bool) {
        self.amplifiers = on;
    }

    /// True joint angles (rad).
    pub fn position(&self) -> Joints {
        self.q
    }

    /// True joint rates (rad/s).
    pub fn velocity(&self) -> Joints {
        self.qd
    }

    /// The torque the drives applied in the last step (N·m, after limits).
    pub fn applied_torque(&self) -> Joints {
        self.applied
    }

    /// The encoders: joint angles quantised to motor counts through the gears.
    pub fn encoders(&self) -> Joints {
        let res = self.params.resolution();
        self.q.map(|x| (x / res).round() * res)
    }

    /// The geometric Jacobian at the true pose.
    pub fn jacobian(&self) -> nalgebra::SMatrix<f64, 6, 6> {
        self.rigid.chain.jacobian(&self.q)
    }

    /// Advance by `dt` (s) in `substeps` RK4 steps with the joint torque
    /// command `torque` (N·m) and a tool wrench `[F; M]` (N, N·m, base frame)
    /// that the environment computes from the tool pose and twist.
    pub fn step(
        &mut self,
        torque: &Joints,
        dt: f64,
        substeps: usize,
        mut wrench: impl FnMut(&nalgebra::Isometry3<f64>, &SVector<f64, 6>) -> SVector<f64, 6>,
    ) {
        let p = self.params;
        self.applied = if self.amplifiers {
            Joints::from_fn(|i, _| {
                let t = torque[i];
                if t.is_finite() {
                    t.clamp(-p.torque_limit[i], p.torque_limit[i])
                } else {
                    0.0
                }
            })
        } else {
            Joints::zeros()
        };
        let rotor = p.rotor_inertia * p.gear_ratio * p.gear_ratio;
        let h = dt / substeps.max(1) as f64;
        for _ in 0..substeps.max(1) {
            let chain = self.rigid.chain;
            let pose = chain.forward(&self.q);
            let j = chain.jacobian(&self.q);
            let ext = j.transpose() * wrench(&pose, &(j * self.qd));
            let x = Self::pack(&self.q, &self.qd);
            let applied = self.applied;
            let rigid = &self.rigid;
            let next = rk4(&x, 0.0, h, |x, _| {
                let (q, qd) = Self::unpack(x);
                let mut tau = applied + ext;
                for i in 0..6 {
                    tau[i] -= p.viscous[i] * qd[i] + coulomb(p.coulomb[i], qd[i]);
                    let (lo, hi) = (p.limits.0[i], p.limits.1[i]);
                    if q[i] > hi {
                        tau[i] -= p.stop.0 * (q[i] - hi) + p.stop.1 * qd[i].max(0.0);
                    } else if q[i] < lo {
                        tau[i] -= p.stop.0 * (q[i] - lo) + p.stop.1 * qd[i].min(0.0);
                    }
                }
                let bias = rigid.inverse_dynamics(&q, &qd, &Joints::zeros(), 1.0);
                let mut m = rigid.mass_matrix(&q);
                for i in 0..6 {
                    m[(i, i)] += rotor;
                }
                let qdd = m
                    .cholesky()
                    .map_or(Joints::zeros(), |c| c.solve(&(tau - bias)));
                Self::pack(&qd, &qdd)
            });
            (self.q, self.qd) = Self::unpack(&next);
        }
    }

    fn pack(a: &Joints, b: &Joints) -> SVector<f64, 12> {
        SVector::<f64, 12>::from_fn(|i, _| if i < 6 { a[i] } else { b[i - 6] })
    }

    fn unpack(x: &SVector<f64, 12>) -> (Joints, Joints) {
        (
            Joints::from_fn(|i, _| x[i]),
            Joints::from_fn(|i, _| x[i + 6]),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_wrench(_: &nalgebra::Isometry3<f64>, _: &SVector<f64, 6>) -> SVector<f64, 6> {
        SVector::zeros()
    }

    #[test]
    fn encoders_resolve_100000_counts_per_joint_turn() {
        let a = CrsA465::new(CrsA465Params::default(), Joints::repeat(0.123_456));
        let res = std::f64::consts::TAU / 100_000.0;
        let e = a.encoders();
        assert!(e
            .iter()
            .all(|x| ((x / res) - (x / res).round()).abs() < 1e-9));
        assert!((e[0] - 0.123_456).abs() <= res / 2.0);
    }

    #[test]
    fn gravity_compensation_with_the_true_model_holds_the_arm() {
        let p = CrsA465Params::default();
        let q0 = Joints::from([0.2, 0.4, 0.3, 0.1, 0.6, 0.0]);
        let mut a = CrsA465::new(p, q0);
        a.set_amplifiers(true);
        let g = p.rigid().gravity_torque(&q0);
        for _ in 0..1000 {
            a.step(&g, 1e-3, 2, no_wrench);
        }
        assert!(
            (a.position() - q0).abs().max() < 1e-6,
            "{}",
            a.position() - q0
        );
    }

    #[test]
    fn an_unpowered_arm_falls_onto_its_stops_and_stays_bounded() {
        let p = CrsA465Params::default();
        let mut a = CrsA465::new(p, Joints::from([0.0, 1.2, 0.0, 0.0, 0.0, 0.0]));
        for _ in 0..3000 {
            a.step(&Joints::repeat(100.0), 1e-3, 4, no_wrench);
        }
        let (lo, hi) = p.limits;
        for i in 0..6 {
            let q = a.position()[i];
            assert!(
                q.is_finite() && q > lo[i] - 0.05 && q < hi[i] + 0.05,
                "joint {i} at {q}"
            );
        }
        assert_eq!(a.applied_torque(), Joints::zeros());
    }

    #[test]
    fn a_tool_force_enters_through_the_jacobian_transpose() {
        // Held by the true gravity torque, a 10 N push along the base's x at
        // the tool moves the arm the way Jᵀ F says (sign of the first step).
        let p = CrsA465Params::default();
        let q0 = Joints::from([0.0, 0.4, 0.3, 0.0, 0.6, 0.0]);
        let mut a = CrsA465::new(p, q0);
        a.set_amplifiers(true);
        let g = p.rigid().gravity_torque(&q0);
        let f = SVector::<f64, 6>::from([10.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let expected = a.jacobian().transpose() * f;
        a.step(&g, 1e-3, 2, |_, _| f);
        let moved = a.velocity();
        let (i, _) = expected.iamax_full();
        assert!(
            moved[i].signum() == expected[i].signum() && moved[i].abs() > 0.0,
            "{moved} vs {expected}"
        );
    }

    #[test]
    fn the_identified_model_differs_from_the_truth() {
        let p = CrsA465Params::default();
        let n = p.identified();
        let q = Joints::from([0.2, 0.4, 0.3, 0.1, 0.6, 0.0]);
        let (gt, gn) = (p.rigid().gravity_torque(&q), n.rigid().gravity_torque(&q));
        let rel = (gt - gn).norm() / gt.norm();
        assert!((0.02..0.3).contains(&rel), "{rel}");
    }
}
