use super::*;
use crate::arm::{ArmParams, GRAVITY};
use crate::kinematics::dh::DhLink;
use nalgebra::Vector3 as V3;
use proptest::prelude::*;
use std::f64::consts::FRAC_PI_2;

/// The 3-DOF arm of 000 as a DH chain: base yaw, then two pitch joints whose
/// angles are measured from the downward vertical ([`crate::arm`]).
fn arm_as_chain(p: &ArmParams) -> RigidChain<3> {
    let rod =
        |m: f64, l: f64| Matrix3::from_diagonal(&V3::new(0.0, m * l * l / 12.0, m * l * l / 12.0));
    RigidChain {
        chain: DhChain {
            links: [
                DhLink {
                    d: 0.0,
                    a: 0.0,
                    alpha: FRAC_PI_2,
                    offset: 0.0,
                },
                DhLink {
                    d: 0.0,
                    a: p.link2_length,
                    alpha: 0.0,
                    offset: -FRAC_PI_2,
                },
                DhLink {
                    d: 0.0,
                    a: p.ee_length,
                    alpha: 0.0,
                    offset: 0.0,
                },
            ],
        },
        links: [
            // The turntable: inertia about the vertical, which is frame 1's y.
            LinkInertia {
                mass: 0.0,
                com: V3::zeros(),
                inertia: Matrix3::from_diagonal(&V3::new(0.0, p.base_inertia, 0.0)),
            },
            LinkInertia {
                mass: p.link2_mass,
                com: V3::new(p.link2_com - p.link2_length, 0.0, 0.0),
                inertia: rod(p.link2_mass, p.link2_length),
            },
            LinkInertia {
                mass: p.ee_mass,
                com: V3::new(p.ee_com - p.ee_length, 0.0, 0.0),
                inertia: rod(p.ee_mass, p.ee_length),
            },
        ],
        gravity: V3::new(0.0, 0.0, -GRAVITY),
    }
}

proptest! {
    /// RNEA against the closed-form Lagrangian of `crate::arm`: mass matrix,
    /// velocity terms and gravity agree on random states.
    #[test]
    fn newton_euler_agrees_with_the_lagrangian_of_the_3dof_arm(
        q in proptest::array::uniform3(-1.5f64..1.5),
        qd in proptest::array::uniform3(-2.0f64..2.0),
    ) {
        let p = ArmParams::default();
        let rc = arm_as_chain(&p);
        let (q, qd) = (V3::from(q), V3::from(qd));
        let dm = (rc.mass_matrix(&q) - p.mass_matrix(&q)).abs().max();
        prop_assert!(dm < 1e-9, "M differs by {dm}");
        let dg = (rc.gravity_torque(&q) - p.gravity(&q)).abs().max();
        prop_assert!(dg < 1e-9, "G differs by {dg}");
        let dc = (rc.velocity_torque(&q, &qd) - p.coriolis(&q, &qd)).abs().max();
        prop_assert!(dc < 1e-9, "c differs by {dc}");
    }

    /// The mass matrix of the CRS-like 6-DOF chain is symmetric positive
    /// definite, and gravity is the gradient of the potential energy.
    #[test]
    fn six_dof_mass_matrix_and_gravity_are_consistent(q in proptest::array::uniform6(-2.0f64..2.0)) {
        let rc = six_dof();
        let q = SVector::<f64, 6>::from(q);
        let m = rc.mass_matrix(&q);
        prop_assert!((m - m.transpose()).abs().max() < 1e-9);
        prop_assert!(m.cholesky().is_some());
        let g = rc.gravity_torque(&q);
        let h = 1e-6;
        for i in 0..6 {
            let (mut qp, mut qm) = (q, q);
            qp[i] += h;
            qm[i] -= h;
            let dv = (rc.potential_energy(&qp) - rc.potential_energy(&qm)) / (2.0 * h);
            prop_assert!((dv - g[i]).abs() < 1e-5, "joint {i}: dV/dq {dv} vs G {}", g[i]);
        }
    }
}

/// A 6-DOF chain with CRS A465 geometry and rod-like links (a test body, not
/// the plant's identified parameters).
fn six_dof() -> RigidChain<6> {
    let chain = crate::kinematics::crs_a465::chain();
    let link = |mass: f64, com: V3<f64>, i: f64| LinkInertia {
        mass,
        com,
        inertia: Matrix3::from_diagonal(&V3::new(i, i * 1.2, i * 0.8)),
    };
    RigidChain {
        chain,
        links: [
            link(8.0, V3::new(0.0, 0.1, 0.0), 0.05),
            link(6.0, V3::new(-0.15, 0.0, 0.05), 0.06),
            link(3.0, V3::new(0.0, 0.0, 0.02), 0.02),
            link(2.0, V3::new(0.0, -0.1, 0.0), 0.01),
            link(1.0, V3::new(0.0, 0.0, 0.01), 0.003),
            link(0.5, V3::new(0.0, 0.0, -0.03), 0.001),
        ],
        gravity: V3::new(0.0, 0.0, -GRAVITY),
    }
}

#[test]
fn an_unforced_chain_conserves_energy() {
    // RK4 at 0.1 ms for 2 s from a swinging start, no torque, no friction.
    let rc = six_dof();
    let mut q = SVector::<f64, 6>::from([0.1, 0.4, -0.3, 0.5, 0.7, 0.2]);
    let mut qd = SVector::<f64, 6>::from([0.5, -0.3, 0.8, 1.0, -0.5, 2.0]);
    let energy = |q: &SVector<f64, 6>, qd: &SVector<f64, 6>| {
        rc.kinetic_energy(q, qd) + rc.potential_energy(q)
    };
    let e0 = energy(&q, &qd);
    let tau = SVector::<f64, 6>::zeros();
    let dt = 1e-4;
    for _ in 0..20_000 {
        let f = |q: &SVector<f64, 6>, qd: &SVector<f64, 6>| (*qd, rc.forward_dynamics(q, qd, &tau));
        let (k1q, k1v) = f(&q, &qd);
        let (k2q, k2v) = f(&(q + k1q * dt / 2.0), &(qd + k1v * dt / 2.0));
        let (k3q, k3v) = f(&(q + k2q * dt / 2.0), &(qd + k2v * dt / 2.0));
        let (k4q, k4v) = f(&(q + k3q * dt), &(qd + k3v * dt));
        q += (k1q + 2.0 * k2q + 2.0 * k3q + k4q) * dt / 6.0;
        qd += (k1v + 2.0 * k2v + 2.0 * k3v + k4v) * dt / 6.0;
    }
    let drift = (energy(&q, &qd) - e0).abs();
    assert!(
        drift < 1e-6 * (1.0 + e0.abs()),
        "energy drifted by {drift} J of {e0}"
    );
}
