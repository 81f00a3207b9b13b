//! Parameters of the simulated hydraulic arm: the datasheet values an
//! integrator would identify (the controllers' nominal model) and the true
//! plant, which differs from them parameter by parameter.

use crate::encoder::EncoderParams;
use crate::friction::Stiction;
use crate::sensors::PressureSensorParams;
use crate::valve::ValveParams;
use teleop_control::arm::{ArmParams, CylinderMount};
use teleop_control::hydraulic::CylinderParams;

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
    /// Break-away friction and Stribeck velocity (N·m, rad/s).
    pub stiction: Stiction,
}

/// True parameters of the hydraulic arm.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct HydraulicArmParams {
    /// Rigid-body mass properties.
    pub arm: ArmParams,
    /// Joint 2 to the tool point where the tool meets the wall and holds a
    /// payload (m).
    pub tool_length: f64,
    /// Viscous joint (bearing) damping per joint (N·m·s/rad).
    pub joint_damping: [f64; 3],
    /// Base motor.
    pub base: BaseMotorParams,
    /// Link-2 and end-effector cylinders with their valves.
    pub cylinders: [CylinderParams; 2],
    /// Non-idealities of the two valves.
    pub valves: [ValveParams; 2],
    /// Break-away friction of the two cylinders' seals (N, m/s).
    pub seals: [Stiction; 2],
    /// Joint encoders.
    pub encoder: EncoderParams,
    /// Chamber-pressure transducers (all four alike).
    pub pressure_sensor: PressureSensorParams,
    /// RK4 sub-steps per control period.
    pub substeps: u32,
}

/// How far the default true plant is from its datasheet (`true/datasheet − 1`),
/// within the ranges of issue 6. Each is a plausible cause, not a fit:
pub mod deviation {
    /// Base turntable inertia: hose bundle and slewing ring not in the CAD model.
    pub const BASE_INERTIA: f64 = 0.25;
    /// Link 2 mass: hoses, valve block and oil along the link.
    pub const LINK2_MASS: f64 = 0.15;
    /// End-effector mass: tool adaptor, fittings and oil.
    pub const EE_MASS: f64 = 0.20;
    /// Link 2 centre of mass: moves out with the valve block at its end.
    pub const LINK2_COM: f64 = 0.08;
    /// End-effector centre of mass: moves in with the fittings at its root.
    pub const EE_COM: f64 = -0.06;
    /// Viscous damping (bearings and seals): cold oil, worn seals.
    pub const DAMPING: f64 = 0.30;
    /// Valve flow gain per cylinder: catalogue tolerance plus hose losses.
    pub const FLOW_GAIN: [f64; 2] = [-0.15, 0.12];
    /// Piston areas: a re-sealed cylinder of the next bore tolerance band.
    pub const PISTON_AREA: [f64; 2] = [0.03, -0.02];
    /// Annulus areas: a rod of another diameter than the drawing's.
    pub const ANNULUS_AREA: [f64; 2] = [-0.04, 0.05];
    /// Supply pressure: pressure drop in the supply line under flow.
    pub const SUPPLY_PRESSURE: f64 = -0.05;
    /// Effective bulk modulus: entrained air and hose compliance.
    pub const BULK_MODULUS: f64 = -0.30;
}

impl HydraulicArmParams {
    /// The datasheet arm: a 1.6 m dismantling arm hanging from a gantry above
    /// the work (pitch angles from the downward vertical), 14 MPa supply,
    /// Ø63/36 mm and Ø50/28 mm cylinders, 40 and 25 L/min valves, 800 MPa
    /// bulk modulus, 17-bit encoders; ideal valves and sensors. Its mass,
    /// damping and cylinder values are the controllers' default nominal model.
    pub fn datasheet() -> Self {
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
        let no_stiction = |fc: f64, v: f64| Stiction {
            static_friction: fc,
            stribeck_velocity: v,
        };
        Self {
            arm: ArmParams::default(),
            tool_length: 0.6,
            joint_damping: [8.0, 6.0, 3.0],
            base: BaseMotorParams {
                torque_limit: 800.0,
                time_constant: 0.002,
                coulomb: 8.0,
                stiction: no_stiction(8.0, 0.02),
            },
            cylinders: [
                cylinder(0.063, 0.036, 40.0, 0.45, 0.12, 300.0, 2000.0),
                cylinder(0.050, 0.028, 25.0, 0.30, 0.09, 200.0, 1500.0),
            ],
            valves: [ValveParams::IDEAL; 2],
            seals: [no_stiction(300.0, 0.005), no_stiction(200.0, 0.005)],
            encoder: EncoderParams {
                counts_per_rev: 1 << 17,
                noise_std: 0.0,
            },
            pressure_sensor: PressureSensorParams {
                range: 25.0e6,
                bits: 0,
                noise_std: 0.0,
                time_constant: 0.0,
            },
            substeps: 2,
        }
    }

    /// This plant with masses and inertias scaled by `1 + inertia`, viscous
    /// damping by `1 + damping`, bulk modulus by `1 + bulk_modulus` and valve
    /// flow gain by `1 + flow_gain` (the `[mismatch]` shortcut).
    pub fn scaled(&self, inertia: f64, damping: f64, bulk_modulus: f64, flow_gain: f64) -> Self {
        let mut p = *self;
        p.arm = p.arm.scaled_mass(1.0 + inertia);
        p.joint_damping = p.joint_damping.map(|b| b * (1.0 + damping));
        for c in &mut p.cylinders {
            c.viscous_friction *= 1.0 + damping;
            c.bulk_modulus *= 1.0 + bulk_modulus;
            c.rated_flow *= 1.0 + flow_gain;
        }
        p
    }
}

impl Default for HydraulicArmParams {
    /// The true plant: the [datasheet](Self::datasheet) arm off by the
    /// [`deviation`]s, with real valves ([`ValveParams::default`]), seal and
    /// bearing stiction (break-away 1.5 × Coulomb), encoders with 1 count RMS
    /// noise, and 12-bit lagged noisy pressure transducers.
    fn default() -> Self {
        use deviation as d;
        // six significant digits, so that the values read as written in configs/sim.toml
        let r = |x: f64| format!("{x:.5e}").parse::<f64>().unwrap_or(x);
        let mut p = Self::datasheet();
        let a = &mut p.arm;
        a.base_inertia = r(a.base_inertia * (1.0 + d::BASE_INERTIA));
        a.link2_mass = r(a.link2_mass * (1.0 + d::LINK2_MASS));
        a.ee_mass = r(a.ee_mass * (1.0 + d::EE_MASS));
        a.link2_com = r(a.link2_com * (1.0 + d::LINK2_COM));
        a.ee_com = r(a.ee_com * (1.0 + d::EE_COM));
        p.joint_damping = p.joint_damping.map(|b| r(b * (1.0 + d::DAMPING)));
        for (i, c) in p.cylinders.iter_mut().enumerate() {
            c.viscous_friction = r(c.viscous_friction * (1.0 + d::DAMPING));
            c.rated_flow = r(c.rated_flow * (1.0 + d::FLOW_GAIN[i]));
            c.piston_area = r(c.piston_area * (1.0 + d::PISTON_AREA[i]));
            c.annulus_area = r(c.annulus_area * (1.0 + d::ANNULUS_AREA[i]));
            c.supply_pressure = r(c.supply_pressure * (1.0 + d::SUPPLY_PRESSURE));
            c.bulk_modulus = r(c.bulk_modulus * (1.0 + d::BULK_MODULUS));
            p.seals[i].static_friction = 1.5 * c.coulomb_friction;
        }
        p.base.stiction.static_friction = 1.5 * p.base.coulomb;
        p.valves = [
            ValveParams::default(),
            ValveParams {
                null_bias: -0.008,
                ..ValveParams::default()
            },
        ];
        // A 17-bit absolute encoder read at 1 kHz flickers by about one count;
        // 1 count RMS (0.0027°) also covers the vibration of its coupling.
        p.encoder.noise_std = r(p.encoder.resolution().to_degrees()).to_radians();
        p.pressure_sensor = PressureSensorParams::default();
        p
    }
}
