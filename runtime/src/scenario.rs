//! The experiments of section 6 of 000 as scripted operator scenarios.
//!
//! The figures of 000 are not in the text; the profiles follow what the text
//! says of them (peak angles and their times). Each of those moves one joint
//! while the operator holds the others, as in the paper's experiments.
//! Three more ask what the paper's do not: `all-free` moves every joint at
//! once and fast, `ee-impact` hits the wall, `payload` picks up and puts
//! down a mass. And the three environments of 001 chapter 5 that
//! `teleop compare` runs every scheme through ([`comparison`]).

use nalgebra::Vector3;
use teleop_sim::environment::Give;
use teleop_sim::Trajectory;

/// Values 000 reports for one joint (deg).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperError {
    /// Maximum |leader − follower| (deg).
    pub max_deg: f64,
    /// Mean |leader − follower| (deg).
    pub mean_deg: f64,
}

/// Joint names used in reports, in joint order.
pub const JOINT_NAMES: [&str; 3] = ["base", "link2", "end_effector"];

/// What 000 reports for base (exp. 5), link 2 (exp. 3) and end effector (exp. 1).
pub const PAPER: [PaperError; 3] = [
    PaperError {
        max_deg: 1.528,
        mean_deg: 0.09,
    },
    PaperError {
        max_deg: 0.5373,
        mean_deg: 0.23,
    },
    PaperError {
        max_deg: 0.6865,
        mean_deg: 0.32,
    },
];

/// A scenario: the operator's script and whether the wall is there.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name used on the command line.
    pub name: &'static str,
    /// One-line description.
    pub description: &'static str,
    /// Experiments of 000 it reproduces.
    pub experiments: &'static str,
    /// Simulated duration (s).
    pub duration: f64,
    /// Start pose of both arms (rad).
    pub start: Vector3<f64>,
    /// Operator's target trajectory.
    pub trajectory: Trajectory,
    /// Whether the end effector meets a wall.
    pub contact: bool,
    /// When the tool picks a payload up and puts it down `(s, s)`.
    pub payload: Option<(f64, f64)>,
    /// Whether the wall gives way past a force (the box lid of 001 §5.1);
    /// `None`: rigid as `[environment]` makes it.
    pub give: Option<Give>,
}

fn waypoints(deg: &[(f64, f64)]) -> Vec<(f64, f64)> {
    deg.iter().map(|&(t, a)| (t, a.to_radians())).collect()
}

/// All scenarios: those of section 6 in its order, then the three new ones.
pub fn all() -> Vec<Scenario> {
    let held = |a: f64| waypoints(&[(0.0, a)]);
    vec![
        Scenario {
            name: "ee-free",
            description: "end effector 0 -> 90 -> 0 deg in free space, link 2 held at 30 deg",
            experiments: "1-2",
            duration: 100.0,
            start: Vector3::new(0.0, 30f64.to_radians(), 0.0),
            trajectory: Trajectory {
                joints: [held(0.0), held(30.0), waypoints(&[(5.0, 0.0), (45.4, 90.0), (50.0, 90.0), (90.0, 0.0)])],
            },
            contact: false,
            payload: None,
            give: None,
        },
        Scenario {
            name: "link2-free",
            description: "link 2 0 -> 85 -> 0 deg in free space, end effector held at 20 deg",
            experiments: "3-4",
            duration: 80.0,
            start: Vector3::new(0.0, 0.0, 20f64.to_radians()),
            trajectory: Trajectory {
                joints: [held(0.0), waypoints(&[(3.0, 0.0), (37.4, 85.0), (42.0, 85.0), (75.0, 0.0)]), held(20.0)],
            },
            contact: false,
            payload: None,
            give: None,
        },
        Scenario {
            name: "base-free",
            description: "base 0 -> 128.5 deg in 4 s, back, then a slower 0 -> 90 -> 0 sweep; link 2 and end effector held at 30 deg",
            experiments: "5-6",
            duration: 55.0,
            start: Vector3::new(0.0, 30f64.to_radians(), 30f64.to_radians()),
            trajectory: Trajectory {
                joints: [
                    waypoints(&[(0.5, 0.0), (4.5, 128.5), (10.0, 128.5), (20.0, 0.0), (25.0, 0.0), (40.0, 90.0), (42.0, 90.0), (52.0, 0.0)]),
                    held(30.0),
                    held(30.0),
                ],
            },
            contact: false,
            payload: None,
            give: None,
        },
        Scenario {
            name: "ee-contact",
            description: "end effector: free 0 -> 40 -> 0 deg, then pushed 25 deg past a wall at 45 deg (contact from ~98 s), held, pulled back",
            experiments: "7-8",
            duration: 140.0,
            start: Vector3::new(0.0, 30f64.to_radians(), 0.0),
            trajectory: Trajectory {
                joints: [
                    held(0.0),
                    held(30.0),
                    waypoints(&[(5.0, 0.0), (30.0, 40.0), (35.0, 40.0), (60.0, 0.0), (85.0, 0.0), (105.0, 70.0), (115.0, 70.0), (135.0, 0.0)]),
                ],
            },
            contact: true,
            payload: None,
            give: None,
        },
        Scenario {
            name: "all-free",
            description: "all three joints at once at 30-60 deg/s peak (base +-90, link 2 10..80, end effector 0..80 deg): the base inertia changes several-fold with link 2's pose",
            experiments: "-",
            duration: 20.0,
            start: Vector3::new(0.0, 20f64.to_radians(), 10f64.to_radians()),
            trajectory: Trajectory {
                joints: [
                    waypoints(&[(1.0, 0.0), (4.0, 90.0), (5.0, 90.0), (8.0, 0.0), (9.0, 0.0), (12.0, -80.0), (13.0, -80.0), (16.0, 0.0)]),
                    waypoints(&[(1.0, 20.0), (4.0, 80.0), (5.0, 80.0), (8.0, 10.0), (9.0, 10.0), (12.0, 70.0), (13.0, 70.0), (16.0, 20.0)]),
                    waypoints(&[(1.0, 10.0), (4.0, 70.0), (5.0, 70.0), (8.0, 0.0), (9.0, 0.0), (12.0, 80.0), (13.0, 80.0), (16.0, 10.0)]),
                ],
            },
            contact: false,
            payload: None,
            give: None,
        },
        Scenario {
            name: "ee-impact",
            description: "end effector 0 -> 65 deg in 3 s: reaches the wall at 45 deg at about 37 deg/s, pushes, held, pulled back",
            experiments: "-",
            duration: 20.0,
            start: Vector3::new(0.0, 30f64.to_radians(), 0.0),
            trajectory: Trajectory {
                joints: [held(0.0), held(30.0), waypoints(&[(2.0, 0.0), (5.0, 65.0), (11.0, 65.0), (16.0, 0.0)])],
            },
            contact: true,
            payload: None,
            give: None,
        },
        Scenario {
            name: "payload",
            description: "reach, pick up a payload at the tool at 10 s (environment.payload_kg, 10 kg), carry it (base 0 -> 60, link 2 50 -> 40, end effector 40 -> 60 deg), put it down at 25 s, return",
            experiments: "-",
            duration: 40.0,
            start: Vector3::new(0.0, 30f64.to_radians(), 20f64.to_radians()),
            trajectory: Trajectory {
                joints: [
                    waypoints(&[(12.0, 0.0), (20.0, 60.0), (27.0, 60.0), (35.0, 0.0)]),
                    waypoints(&[(2.0, 30.0), (8.0, 50.0), (12.0, 50.0), (20.0, 40.0), (27.0, 40.0), (35.0, 30.0)]),
                    waypoints(&[(2.0, 20.0), (8.0, 40.0), (12.0, 40.0), (20.0, 60.0), (27.0, 60.0), (35.0, 20.0)]),
                ],
            },
            contact: false,
            payload: Some((10.0, 25.0)),
            give: None,
        },
    ]
}

/// The environments of 001 chapter 5 as scenarios for `teleop compare`, in
/// the order `free`, `compliant`, `stiff` ([`ENVIRONMENTS`]); each is named
/// `compare-<environment>`. The wall is `[environment]`'s (at
/// `position_deg`, 45° by default), and `teleop compare` sets its preset:
/// `compliant` for the lid, `stiff` for the surface.
pub fn comparison() -> Vec<Scenario> {
    let held = |a: f64| waypoints(&[(0.0, a)]);
    vec![
        Scenario {
            name: "compare-free",
            description: "free motion: end effector 0 -> 60 -> 0 deg while the base turns 0 -> 30 -> 0 deg, link 2 held at 30 deg",
            experiments: "001 5.3",
            duration: 20.0,
            start: Vector3::new(0.0, 30f64.to_radians(), 0.0),
            trajectory: Trajectory {
                joints: [
                    waypoints(&[(2.0, 0.0), (8.0, 30.0), (10.0, 30.0), (16.0, 0.0)]),
                    held(30.0),
                    waypoints(&[(2.0, 0.0), (8.0, 60.0), (10.0, 60.0), (16.0, 0.0)]),
                ],
            },
            contact: false,
            payload: None,
            give: None,
        },
        Scenario {
            name: "compare-compliant",
            description: "001 5.1's box lid: end effector 0 -> 60 deg onto a lid at 45 deg that gives way past 7 N (then 50 N/m), held, pulled back",
            experiments: "001 5.1, 5.4",
            duration: 20.0,
            start: Vector3::new(0.0, 30f64.to_radians(), 0.0),
            trajectory: Trajectory {
                joints: [
                    held(0.0),
                    held(30.0),
                    waypoints(&[(2.0, 0.0), (7.0, 60.0), (12.0, 60.0), (17.0, 0.0)]),
                ],
            },
            contact: true,
            payload: None,
            give: Some(Give::BOX_LID),
        },
        Scenario {
            name: "compare-stiff",
            description: "001 5.2's writing on a rigid surface: end effector pushed 15 deg past a stiff wall at 45 deg, glides along it as the base turns 0 -> 10 -> -10 -> 0 deg, pulled back",
            experiments: "001 5.2, 5.5",
            duration: 28.0,
            start: Vector3::new(0.0, 30f64.to_radians(), 0.0),
            trajectory: Trajectory {
                joints: [
                    waypoints(&[(8.0, 0.0), (12.0, 10.0), (16.0, -10.0), (20.0, 0.0)]),
                    held(30.0),
                    waypoints(&[(2.0, 0.0), (6.0, 60.0), (22.0, 60.0), (26.0, 0.0)]),
                ],
            },
            contact: true,
            payload: None,
            give: None,
        },
    ]
}

/// The environments of [`comparison`], by the names `teleop compare` takes.
pub const ENVIRONMENTS: [&str; 3] = ["free", "compliant", "stiff"];

/// Look a scenario up by name (those of [`all`], then of [`comparison`]).
pub fn find(name: &str) -> Option<Scenario> {
    all()
        .into_iter()
        .chain(comparison())
        .find(|s| s.name == name)
}
