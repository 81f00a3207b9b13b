//! The simulated hardware of the 6-DOF system behind the stations' traits:
//! the CRS A465 with its environment ([`SlavePlant`]) and the twin
//! pantograph with the operator's hand on it ([`MasterPlant`]). The
//! lockstep simulator and the daemons' `backend = "sim"` step the same ones.

use super::station::{MasterHardware, MasterJoints, SlaveHardware, SlaveJoints};
use nalgebra::{Isometry3, Vector3};
use teleop_control::cartesian::Twist;
use teleop_control::kinematics::crs_a465;
use teleop_sim::cartesian_env::{BoxLid, StiffSurface};
use teleop_sim::crs_a465::CrsA465;
use teleop_sim::ft_sensor::ForceSensor;
use teleop_sim::pantograph_device::PantographDevice;

/// What the tool meets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Environment {
    /// Free space.
    Free,
    /// The compliant box lid of 001 §5.1 (yields at about 7 N).
    BoxLid(BoxLid),
    /// The stiff surface of 001 §5.2 that the tool writes on.
    Stiff(StiffSurface),
}

impl Environment {
    /// The wrench on the tool at `p` moving at `v` (m, m/s), base frame.
    pub fn wrench(&mut self, p: &Vector3<f64>, v: &Vector3<f64>) -> Twist {
        match self {
            Environment::Free => Twist::zeros(),
            Environment::BoxLid(lid) => lid.wrench(p, v),
            Environment::Stiff(s) => s.wrench(p, v),
        }
    }
}

/// RK4 substeps of the arm per control period.
const SUBSTEPS: usize = 2;

/// The simulated CRS A465 and what its tool meets, with a wrist
/// force/torque sensor if the scheme needs one (KFB).
#[derive(Debug, Clone)]
pub struct SlavePlant {
    arm: CrsA465,
    environment: Environment,
    command: SlaveJoints,
    wrench: Twist,
    /// The sensor and its reading after the last step.
    sensor: Option<(ForceSensor<6>, Twist)>,
}

impl SlavePlant {
    /// The arm `arm` in `environment`.
    pub fn new(arm: CrsA465, environment: Environment) -> Self {
        Self {
            arm,
            environment,
            command: SlaveJoints::zeros(),
            wrench: Twist::zeros(),
            sensor: None,
        }
    }

    /// The same plant with a wrist force/torque sensor on the tool: it
    /// samples the true contact wrench after every step.
    pub fn with_sensor(mut self, sensor: ForceSensor<6>) -> Self {
        self.sensor = Some((sensor, Twist::zeros()));
        self
    }

    /// The wrist sensor's reading after the last step (N, N·m, base frame),
    /// `None` without a sensor.
    pub fn sensor(&self) -> Option<Twist> {
        self.sensor.as_ref().map(|(_, r)| *r)
    }

    /// Power the drives; off, they give no torque.
    pub fn set_amplifiers(&mut self, on: bool) {
        self.arm.set_amplifiers(on);
        if !on {
            self.command = SlaveJoints::zeros();
        }
    }

    /// Advance by `dt` (s) under the last torque written.
    pub fn step(&mut self, dt: f64) {
        let env = &mut self.environment;
        let last = &mut self.wrench;
        self.arm.step(&self.command, dt, SUBSTEPS, |pose, twist| {
            let w = env.wrench(
                &pose.translation.vector,
                &Vector3::new(twist[0], twist[1], twist[2]),
            );
            *last = w;
            w
        });
        if let Some((sensor, reading)) = &mut self.sensor {
            *reading = sensor.read(&self.wrench, dt);
        }
    }

    /// True joint angles (rad).
    pub fn position(&self) -> SlaveJoints {
        self.arm.position()
    }

    /// True tool pose (base frame).
    pub fn tool(&self) -> Isometry3<f64> {
        crs_a465::chain().forward(&self.arm.position())
    }

    /// The true wrench of the environment on the tool over the last step
    /// (its last substep; N, N·m, base frame): the ground truth of the
    /// estimate, which no sensor of the station sees.
    pub fn contact_wrench(&self) -> Twist {
        self.wrench
    }
}

impl SlaveHardware for SlavePlant {
    fn read(&mut self) -> (SlaveJoints, SlaveJoints) {
        (self.arm.encoders(), self.arm.applied_torque())
    }

    fn write(&mut self, torque: &SlaveJoints) {
        self.command = *torque;
    }
}

/// The simulated twin pantograph with the operator's hand.
#[derive(Debug, Clone)]
pub struct MasterPlant {
    device: PantographDevice,
    command: MasterJoints,
}

impl MasterPlant {
    /// The device `device` (hand and script included).
    pub fn new(device: PantographDevice) -> Self {
        Self {
            device,
            command: MasterJoints::zeros(),
        }
    }

    /// Power the motors; off, they give no torque.
    pub fn set_amplifiers(&mut self, on: bool) {
        self.device.set_amplifiers(on);
        if !on {
            self.command = MasterJoints::zeros();
        }
    }

    /// Advance by `dt` (s) under the last torque written.
    pub fn step(&mut self, dt: f64) {
        self.device.step(&self.command, dt);
    }

    /// True handle pose.
    pub fn pose(&self) -> Isometry3<f64> {
        self.device.pose()
    }

    /// The wrench the hand applies (N, N·m).
    pub fn hand_wrench(&self) -> Twist {
        self.device.hand_wrench()
    }

    /// The device's time (s); the script's is this minus the offset of
    /// [`Self::shift_script`].
    pub fn time(&self) -> f64 {
        self.device.time()
    }

    /// Move the hand's script by `dt` (s) in time, in place (no
    /// allocation): a daemon parks it far ahead until teleoperation starts,
    /// then brings its start to the present.
    pub fn shift_script(&mut self, dt: f64) {
        let script = &mut self.device.hand_mut().script;
        for w in &mut script.waypoints {
            w.0 += dt;
        }
        for b in &mut script.button {
            b.0 += dt;
            b.1 += dt;
        }
    }
}

impl MasterHardware for MasterPlant {
    fn read(&mut self) -> (MasterJoints, bool) {
        (self.device.encoders(), self.device.button())
    }

    fn write(&mut self, torque: &MasterJoints) {
        self.command = *torque;
    }
}
