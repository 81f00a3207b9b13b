//! The 3-DOF hydraulic follower arm of 000 (section 2, Figure 1).
//!
//! * Base: electric servo motor in torque mode (first-order current loop,
//!   saturated), bearing viscous and Coulomb friction.
//! * Link 2 and end effector: each driven by a single-rod cylinder through a
//!   four-way servo valve: first-order saturated spool, orifice flow from
//!   supply and to tank, chamber pressures with the oil's bulk modulus and
//!   cross-piston leakage, seal friction, and the cylinder-to-joint moment arm
//!   of [`CylinderMount`](teleop_control::arm::CylinderMount).
//! * Coupled rigid-body dynamics of eq 1 (inertia, centrifugal/Coriolis,
//!   gravity) from [`ArmParams`], plus the environment's contact torque.
//!
//! State (13): `θ (3), θ̇ (3), base motor torque, spool (2), p_a, p_b (2 × 2)`.

use crate::encoder::EncoderParams;
use crate::environment::Wall;
use crate::integrate::rk4;
use nalgebra::{SVector, Vector3};
use rand::rngs::SmallRng;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use teleop_control::arm::{ArmParams, CylinderMount};
use teleop_control::hydraulic::CylinderParams;
use teleop_control::station::{FollowerActuation, FollowerHardware, FollowerSensors};

/// Base servo motor (after its gearbox).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct BaseMotorParams {
    /// Joint torque limit (N·m).
    pub torque_limit: f64,
    /// Torque (current) loop time constant (s).
    pub time_constant: f64,
    /// Coulomb friction of gearbox and bearing (N·m).
    pub coulomb: f64,
}

/// True parameters of the hydraulic arm.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct HydraulicArmParams {
    /// Rigid-body mass properties.
    pub arm: ArmParams,
    /// Viscous joint (bearing) damping per joint (N·m·s/rad).
    pub joint_damping: [f64; 3],
    /// Base motor.
    pub base: BaseMotorParams,
    /// Link-2 and end-effector cylinders with their valves.
    pub cylinders: [CylinderParams; 2],
    /// Joint encoders.
    pub encoder: EncoderParams,
    /// Standard deviation of chamber-pressure sensor noise (Pa).
    pub pressure_noise_std: f64,
    /// RK4 sub-steps per control period.
    pub substeps: u32,
}

impl Default for HydraulicArmParams {
    /// A 1.6 m dismantling arm hanging from a gantry above the work (pitch
    /// angles from the downward vertical): 14 MPa supply, Ø63/36 mm and
    /// Ø50/28 mm cylinders, 40 and 25 L/min valves with 4 ms spools, 800 MPa
    /// effective bulk modulus, 17-bit encoders.
    fn default() -> Self {
        let deg = f64::to_radians;
        let cylinder = |bore: f64, rod: f64, flow_lpm: f64, a: f64, b: f64, fc: f64, fv: f64| {
            let piston = std::f64::consts::PI * bore * bore / 4.0;
            CylinderParams {
                piston_area: piston,
                annulus_area: piston - std::f64::consts::PI * rod * rod / 4.0,
                dead_volume: 1.5e-4,
                supply_pressure: 14.0e6,
                tank_pressure: 0.2e6,
                bulk_modulus: 8.0e8,
                rated_flow: flow_lpm / 60_000.0,
                rated_pressure_drop: 3.5e6,
                valve_time_constant: 0.004,
                leakage: 2.0e-13,
                coulomb_friction: fc,
                viscous_friction: fv,
                mount: CylinderMount {
                    a,
                    b,
                    offset: deg(45.0),
                },
                joint_min: deg(-10.0),
                joint_max: deg(100.0),
            }
        };
        Self {
            arm: ArmParams::default(),
            joint_damping: [8.0, 6.0, 3.0],
            base: BaseMotorParams {
                torque_limit: 800.0,
                time_constant: 0.002,
                coulomb: 8.0,
            },
            cylinders: [
                cylinder(0.063, 0.036, 40.0, 0.45, 0.12, 300.0, 2000.0),
                cylinder(0.050, 0.028, 25.0, 0.30, 0.09, 200.0, 1500.0),
            ],
            encoder: EncoderParams {
                counts_per_rev: 1 << 17,
                noise_std: 0.0,
            },
            pressure_noise_std: 0.0,
            substeps: 2,
        }
    }
}

/// Simulated hydraulic arm, with an optional wall in its workspace.
#[derive(Debug, Clone)]
pub struct HydraulicArm {
    params: HydraulicArmParams,
    wall: Option<Wall>,
    state: SVector<f64, 13>,
    command: FollowerActuation,
    powered: bool,
    time: f64,
    rng: SmallRng,
}

impl HydraulicArm {
    /// An arm at rest at `start` (rad) with chamber pressures that hold it
    /// against gravity there; amplifiers off.
    pub fn new(
        params: HydraulicArmParams,
        wall: Option<Wall>,
        start: Vector3<f64>,
        seed: u64,
    ) -> Self {
        let mut state = SVector::<f64, 13>::zeros();
        state.fixed_rows_mut::<3>(0).copy_from(&start);
        let g = params.arm.gravity(&start);
        for (i, c) in params.cylinders.iter().enumerate() {
            let force = g[i + 1] / c.mount.moment_arm(start[i + 1]);
            let pb = 0.35 * c.supply_pressure;
            let pa = (force + pb * c.annulus_area) / c.piston_area;
            state[9 + 2 * i] = pa.clamp(c.tank_pressure, c.supply_pressure);
            state[10 + 2 * i] = pb;
        }
        Self {
            params,
            wall,
            state,
            command: FollowerActuation::SAFE,
            powered: false,
            time: 0.0,
            rng: SmallRng::seed_from_u64(seed),
        }
    }

    /// Switch the amplifiers: off means base torque zero and spools commanded to centre.
    pub fn set_amplifiers(&mut self, on: bool) {
        self.powered = on;
    }

    /// True joint angles (rad).
    pub fn position(&self) -> Vector3<f64> {
        self.state.fixed_rows::<3>(0).into()
    }

    /// True joint velocities (rad/s).
    pub fn velocity(&self) -> Vector3<f64> {
        self.state.fixed_rows::<3>(3).into()
    }

    /// True contact torque of the environment on each joint (N·m), for evaluation only.
    pub fn contact_torque(&self) -> Vector3<f64> {
        self.wall.map_or_else(Vector3::zeros, |w| {
            w.torque(&self.position(), &self.velocity())
        })
    }

    /// True joint torque produced by the actuators now (N·m), for evaluation only.
    pub fn actuator_torque(&self) -> Vector3<f64> {
        actuator_torque(&self.params, &self.state)
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Advance by `dt` (s) with the last written command held (zero-order hold).
    pub fn step(&mut self, dt: f64) {
        let n = self.params.substeps.max(1);
        let h = dt / n as f64;
        let cmd = if self.powered {
            self.command
        } else {
            FollowerActuation::SAFE
        };
        for _ in 0..n {
            let (p, wall) = (&self.params, &self.wall);
            self.state = rk4(&self.state, self.time, h, |x, _| {
                derivative(p, wall, &cmd, x)
            });
            for i in 0..2 {
                let c = &p.cylinders[i];
                for k in [9 + 2 * i, 10 + 2 * i] {
                    self.state[k] = self.state[k].clamp(0.0, 1.5 * c.supply_pressure);
                }
            }
            self.time += h;
        }
    }
}

fn actuator_torque(p: &HydraulicArmParams, x: &SVector<f64, 13>) -> Vector3<f64> {
    let mut t = Vector3::new(x[6] - crate::coulomb(p.base.coulomb, x[3]), 0.0, 0.0);
    for (i, c) in p.cylinders.iter().enumerate() {
        let j = i + 1;
        let r = c.mount.moment_arm(x[j]);
        let v = r * x[3 + j];
        let force = c.pressure_force(x[9 + 2 * i], x[10 + 2 * i])
            - crate::coulomb(c.coulomb_friction, v)
            - c.viscous_friction * v;
        t[j] = force * r;
    }
    t
}

fn derivative(
    p: &HydraulicArmParams,
    wall: &Option<Wall>,
    cmd: &FollowerActuation,
    x: &SVector<f64, 13>,
) -> SVector<f64, 13> {
    let q = Vector3::new(x[0], x[1], x[2]);
    let qd = Vector3::new(x[3], x[4], x[5]);
    let mut dx = SVector::<f64, 13>::zeros();
    let tau_e = wall.map_or_else(Vector3::zeros, |w| w.torque(&q, &qd));
    let damping = Vector3::from(p.joint_damping).component_mul(&qd);
    let rhs = actuator_torque(p, x) - damping - p.arm.coriolis(&q, &qd) - p.arm.gravity(&q) - tau_e;
    // The inertia matrix is block diagonal: base alone, then a 2×2 block.
    let m = p.arm.mass_matrix(&q);
    let det = m[(1, 1)] * m[(2, 2)] - m[(1, 2)] * m[(2, 1)];
    let qdd = Vector3::new(
        rhs[0] / m[(0, 0)],
        (m[(2, 2)] * rhs[1] - m[(1, 2)] * rhs[2]) / det,
        (m[(1, 1)] * rhs[2] - m[(2, 1)] * rhs[1]) / det,
    );
    for j in 0..3 {
        dx[j] = qd[j];
        dx[3 + j] = qdd[j];
    }
    let b = &p.base;
    dx[6] = (cmd.base_torque.clamp(-b.torque_limit, b.torque_limit) - x[6]) / b.time_constant;
    for (i, c) in p.cylinders.iter().enumerate() {
        let j = i + 1;
        let xv = x[7 + i];
        dx[7 + i] = (cmd.spool[i].clamp(-1.0, 1.0) - xv) / c.valve_time_constant;
        let (pa, pb) = (x[9 + 2 * i], x[10 + 2 * i]);
        let (qa, qb) = c.valve_flows(xv, pa, pb);
        let st = c.at(q[j]);
        let vp = st.moment_arm * qd[j];
        let leak = c.leakage * (pa - pb);
        dx[9 + 2 * i] = c.bulk_modulus / st.piston_volume * (qa - c.piston_area * vp - leak);
        dx[10 + 2 * i] = c.bulk_modulus / st.annulus_volume * (qb + c.annulus_area * vp + leak);
    }
    dx
}

impl FollowerHardware for HydraulicArm {
    fn read(&mut self) -> FollowerSensors {
        let q = self.position();
        let enc = self.params.encoder;
        let positions = Vector3::from_fn(|j, _| enc.measure(q[j], &mut self.rng));
        let noise = Normal::new(0.0, self.params.pressure_noise_std.max(0.0)).ok();
        let mut pressures = [[0.0; 2]; 2];
        for (i, pr) in pressures.iter_mut().enumerate() {
            for (k, v) in pr.iter_mut().enumerate() {
                let n = noise.map_or(0.0, |d| d.sample(&mut self.rng));
                *v = self.state[9 + 2 * i + k] + n;
            }
        }
        FollowerSensors {
            positions,
            pressures,
        }
    }

    fn write(&mut self, command: &FollowerActuation) {
        self.command = *command;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unpowered_arm_holds_with_centred_valves() {
        let start = Vector3::new(0.0, 0.5, 0.3);
        let mut arm = HydraulicArm::new(HydraulicArmParams::default(), None, start, 1);
        for _ in 0..2000 {
            arm.step(1e-3);
        }
        let q = arm.position();
        // Centred valves trap the oil: the pitch joints sag only by compliance
        // and leakage (well under a degree in 2 s).
        assert!((q - start).abs().max() < 0.5f64.to_radians(), "{q:?}");
        assert!(q.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn open_valve_extends_the_cylinder_and_raises_the_joint() {
        let start = Vector3::new(0.0, 0.5, 0.3);
        let mut arm = HydraulicArm::new(HydraulicArmParams::default(), None, start, 1);
        arm.set_amplifiers(true);
        arm.write(&FollowerActuation {
            base_torque: 0.0,
            spool: [0.3, 0.0],
        });
        for _ in 0..300 {
            arm.step(1e-3);
        }
        assert!(arm.position()[1] > start[1] + 0.05);
    }
}
