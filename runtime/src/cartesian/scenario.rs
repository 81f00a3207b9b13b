//! The operator's scripts for 001's 6-DOF system (001 chapter 5): free
//! motion, the compliant box lid (§5.1) and writing on a stiff surface
//! (§5.2), each with the link's own delay and with 50 ms each way.
//!
//! Every script starts as 001 §5.6(3) asks: the operator presses and
//! releases the clutch button inside the dextrous workspace, and only then
//! does the slave follow. The slave starts with the tool pointing straight
//! down 45 cm in front of its base, 10 cm above the surface in free motion
//! and 3 cm above it in the contact scenarios.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use teleop_sim::pantograph_device::{CartesianScript, PantographDeviceParams};

/// What the tool meets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    /// Nothing.
    Free,
    /// The compliant lid at `[cartesian] surface_height_m`.
    BoxLid,
    /// The stiff table at `[cartesian] surface_height_m`.
    Table,
}

/// One 6-DOF scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct CartesianScenario {
    /// Name on the command line.
    pub name: &'static str,
    /// One line.
    pub description: &'static str,
    /// Simulated duration (s).
    pub duration: f64,
    /// Constant one-way delay of each direction (ms); `None`: `[sim_link]`'s.
    pub delay_ms: Option<f64>,
    /// What the tool meets.
    pub surface: Surface,
    /// Height of the tool's start above the surface (m).
    pub clearance: f64,
    /// The hand's script, relative to the master's home pose.
    pub script: CartesianScript,
    /// Where the force estimate is judged `(from, until)` (s): while the
    /// script presses on the surface.
    pub contact_window: Option<(f64, f64)>,
}

/// The master's home moved by `d` (m) and turned by `r` (rad, base frame).
pub fn master_at(d: [f64; 3], r: [f64; 3]) -> Isometry3<f64> {
    let home = PantographDeviceParams::default().geometry.home();
    Isometry3::from_parts(
        Translation3::from(home.translation.vector + Vector3::from(d)),
        UnitQuaternion::from_scaled_axis(Vector3::from(r)) * home.rotation,
    )
}

/// Start-up (press and release at home), a move down and aside with a turn
/// of the handle, a clutch stroke back to home while the slave holds, a
/// second move with a tilt, and back.
fn free() -> CartesianScript {
    CartesianScript {
        waypoints: vec![
            (0.4, master_at([0.0; 3], [0.0; 3])),
            (1.2, master_at([0.04, 0.05, -0.05], [0.0, 0.0, 0.3])),
            (1.6, master_at([0.04, 0.05, -0.05], [0.0, 0.0, 0.3])),
            (2.3, master_at([0.0; 3], [0.0; 3])),
            (2.7, master_at([0.0; 3], [0.0; 3])),
            (3.7, master_at([-0.05, -0.04, 0.03], [0.2, 0.0, -0.2])),
            (4.2, master_at([-0.05, -0.04, 0.03], [0.2, 0.0, -0.2])),
            (5.0, master_at([0.0; 3], [0.0; 3])),
        ],
        button: vec![(0.1, 0.2), (1.7, 2.4)],
    }
}

/// Start-up, down 3 cm onto the lid and 1.5 cm on through it as it gives
/// way, a hold, and back up.
fn lid() -> CartesianScript {
    CartesianScript {
        waypoints: vec![
            (0.4, master_at([0.0; 3], [0.0; 3])),
            (1.4, master_at([0.0, 0.0, -0.03], [0.0; 3])),
            (2.6, master_at([0.0, 0.0, -0.045], [0.0; 3])),
            (3.4, master_at([0.0, 0.0, -0.045], [0.0; 3])),
            (4.2, master_at([0.0, 0.0, 0.0], [0.0; 3])),
        ],
        button: vec![(0.1, 0.2)],
    }
}

/// Start-up, down to 2 mm into the table (before the reflected force pushes
/// the hand back), write 8 cm along y and back 4 cm, and lift.
fn writing() -> CartesianScript {
    CartesianScript {
        waypoints: vec![
            (0.4, master_at([0.0; 3], [0.0; 3])),
            (1.2, master_at([0.0, -0.04, -0.032], [0.0; 3])),
            (3.2, master_at([0.0, 0.04, -0.032], [0.0; 3])),
            (4.2, master_at([0.0, 0.0, -0.032], [0.0; 3])),
            (4.9, master_at([0.0, 0.0, 0.0], [0.0; 3])),
        ],
        button: vec![(0.1, 0.2)],
    }
}

/// Every 6-DOF scenario: free, lid, writing, each with `[sim_link]`'s delay
/// and with 50 ms each way.
pub fn all() -> Vec<CartesianScenario> {
    let base = [
        CartesianScenario {
            name: "crs-free",
            description: "6-DOF free motion: moves with turns and tilts of the handle, a clutch stroke between them",
            duration: 5.5,
            delay_ms: None,
            surface: Surface::Free,
            clearance: 0.10,
            script: free(),
            contact_window: None,
        },
        CartesianScenario {
            name: "crs-lid",
            description: "6-DOF compliant box lid (001 §5.1): pressed until it gives way at 7 N, held, released",
            duration: 4.8,
            delay_ms: None,
            surface: Surface::BoxLid,
            clearance: 0.03,
            script: lid(),
            contact_window: Some((1.0, 3.6)),
        },
        CartesianScenario {
            name: "crs-writing",
            description: "6-DOF writing on a stiff surface (001 §5.2): pressed 2 mm in, 8 cm along y and back, lifted",
            duration: 5.4,
            delay_ms: None,
            surface: Surface::Table,
            clearance: 0.03,
            script: writing(),
            contact_window: Some((1.2, 4.2)),
        },
    ];
    let delayed = base.clone().map(|mut s| {
        s.name = match s.name {
            "crs-free" => "crs-free-50ms",
            "crs-lid" => "crs-lid-50ms",
            _ => "crs-writing-50ms",
        };
        s.description = match s.surface {
            Surface::Free => "crs-free with 50 ms delay each way",
            Surface::BoxLid => "crs-lid with 50 ms delay each way",
            Surface::Table => "crs-writing with 50 ms delay each way",
        };
        s.delay_ms = Some(50.0);
        // The slave reacts 50 ms later: judge the contact that much later.
        s.contact_window = s.contact_window.map(|(a, b)| (a + 0.05, b + 0.05));
        s
    });
    base.into_iter().chain(delayed).collect()
}

/// The scenario called `name`.
pub fn find(name: &str) -> Option<CartesianScenario> {
    all().into_iter().find(|s| s.name == name)
}
