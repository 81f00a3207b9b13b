//! Why a station went to its safe state: each fault names the variable, its
//! value with unit, and the limit it crossed.

/// A variable received from the other side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RemoteVariable {
    /// Leader position `x_m` (rad).
    Position,
    /// Leader velocity `ẋ_m` (rad/s).
    Velocity,
    /// Leader operator-torque estimate `τ̂_h` (N·m).
    OperatorTorque,
    /// Follower reaction-torque estimate `τ̂_e` (N·m).
    ReactionTorque,
    /// The 6-DOF master's handle pose: a position component (m) or a
    /// quaternion component (dimensionless).
    MasterPose,
    /// The 6-DOF master's handle twist: `v` (m/s) or `ω` (rad/s).
    MasterTwist,
    /// The 6-DOF slave's wrench estimate: force (N) or moment (N·m).
    Wrench,
}

impl RemoteVariable {
    fn describe(self, value: f64) -> (&'static str, f64, &'static str) {
        match self {
            RemoteVariable::Position => ("position", value.to_degrees(), "deg"),
            RemoteVariable::Velocity => ("velocity", value.to_degrees(), "deg/s"),
            RemoteVariable::OperatorTorque => ("operator torque", value, "N·m"),
            RemoteVariable::ReactionTorque => ("reaction torque", value, "N·m"),
            RemoteVariable::MasterPose => ("master pose component", value, "(m or quaternion)"),
            RemoteVariable::MasterTwist => ("master twist component", value, "(m/s or rad/s)"),
            RemoteVariable::Wrench => ("wrench component", value, "(N or N·m)"),
        }
    }
}

/// Why a station went to its safe state.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Fault {
    /// A sensor returned NaN or infinity (joint index, or `3 + chamber` for pressures).
    NonFiniteSensor {
        /// Joint (or `3 +` chamber index) concerned.
        joint: usize,
    },
    /// A measured joint angle left its range (rad).
    PositionOutOfRange {
        /// Joint.
        joint: usize,
        /// Value (rad).
        value: f64,
        /// Lowest allowed (rad).
        min: f64,
        /// Highest allowed (rad).
        max: f64,
    },
    /// A variable received from the other side is non-finite or out of range.
    InvalidRemote {
        /// Joint.
        joint: usize,
        /// Which variable.
        variable: RemoteVariable,
        /// Value (SI).
        value: f64,
        /// Largest allowed magnitude (SI; for positions the range's nearer bound).
        limit: f64,
    },
    /// The controller produced a non-finite command.
    NonFiniteCommand {
        /// Joint.
        joint: usize,
    },
    /// The follower is further from the leader than allowed: `|x − x_m|` (rad).
    FollowingError {
        /// Joint.
        joint: usize,
        /// `x − x_m` (rad).
        value: f64,
        /// Limit (rad).
        limit: f64,
    },
    /// The follower's own velocity estimate is above its limit (rad/s).
    Overspeed {
        /// Joint.
        joint: usize,
        /// Velocity (rad/s).
        value: f64,
        /// Limit (rad/s).
        limit: f64,
    },
    /// A chamber pressure outside the tank…supply band (Pa): a dead or
    /// disconnected transducer, or a burst line.
    PressureOutOfRange {
        /// Chamber: `2 × cylinder + (0 = piston side, 1 = rod side)`.
        chamber: usize,
        /// Reading (Pa).
        value: f64,
        /// Lowest plausible (Pa).
        min: f64,
        /// Highest plausible (Pa).
        max: f64,
    },
    /// A chamber pressure changed faster than the oil can (Pa/s): a transducer
    /// that died or jumped.
    PressureRate {
        /// Chamber.
        chamber: usize,
        /// Rate of change (Pa/s).
        value: f64,
        /// Limit (Pa/s).
        limit: f64,
    },
    /// A chamber pressure did not change at all while its valve was driven
    /// open or its joint moved, or for longer than its noise allows: a stuck
    /// transducer.
    PressureStuck {
        /// Chamber.
        chamber: usize,
        /// The frozen reading (Pa).
        value: f64,
        /// How long it was frozen (s).
        seconds: f64,
    },
    /// The commanded joint torque stayed at its limit for longer than allowed.
    TorqueSaturated {
        /// Joint.
        joint: usize,
        /// The torque limit (N·m).
        limit: f64,
        /// How long it stayed saturated (s).
        seconds: f64,
    },
    /// The twin pantograph's kinematics refused the encoder readings (the
    /// tip-distance check of 001 §3.2, a NaN, a linkage that cannot close,
    /// a singular Jacobian): a sensor fault of the 6-DOF master.
    MasterKinematics(crate::kinematics::pantograph::PantographError),
    /// The 6-DOF slave's tool is further from the clutch's reference than
    /// allowed (m).
    ToolFollowingError {
        /// `‖p − p_ref‖` (m).
        value: f64,
        /// Limit (m).
        limit: f64,
    },
    /// The passivity observer of the scheme's channel stayed negative for
    /// longer than allowed (`[passivity] max_streak`): the channel has
    /// handed this side more energy than the other side put in.
    Passivity {
        /// Observed energy (J, negative).
        energy: f64,
        /// Consecutive negative ticks.
        ticks: u32,
    },
}

const CHAMBERS: [&str; 4] = [
    "link-2 piston side",
    "link-2 rod side",
    "end-effector piston side",
    "end-effector rod side",
];

fn chamber_name(c: usize) -> &'static str {
    CHAMBERS.get(c).copied().unwrap_or("chamber")
}

impl core::fmt::Display for Fault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Fault::NonFiniteSensor { joint } if joint >= 3 => write!(
                f,
                "non-finite pressure reading ({} chamber)",
                chamber_name(joint - 3)
            ),
            Fault::NonFiniteSensor { joint } => {
                write!(f, "non-finite encoder reading (joint {joint})")
            }
            Fault::PositionOutOfRange {
                joint,
                value,
                min,
                max,
            } => write!(
                f,
                "joint {joint} position {:.3} deg outside {:.1} ..= {:.1} deg",
                value.to_degrees(),
                min.to_degrees(),
                max.to_degrees()
            ),
            Fault::InvalidRemote {
                joint,
                variable,
                value,
                limit,
            } => {
                let (name, v, unit) = variable.describe(value);
                let (_, l, _) = variable.describe(limit);
                write!(
                    f,
                    "invalid {name} {v:.4} {unit} from the other side (joint {joint}; limit {l:.4} {unit})"
                )
            }
            Fault::NonFiniteCommand { joint } => {
                write!(f, "non-finite torque command (joint {joint})")
            }
            Fault::FollowingError {
                joint,
                value,
                limit,
            } => write!(
                f,
                "joint {joint} following error {:.2} deg above its limit {:.2} deg",
                value.to_degrees(),
                limit.to_degrees()
            ),
            Fault::Overspeed {
                joint,
                value,
                limit,
            } => write!(
                f,
                "joint {joint} velocity {:.1} deg/s above its limit {:.1} deg/s",
                value.to_degrees(),
                limit.to_degrees()
            ),
            Fault::PressureOutOfRange {
                chamber,
                value,
                min,
                max,
            } => write!(
                f,
                "{} pressure {:.3} MPa outside {:.3} ..= {:.3} MPa (dead transducer or burst line)",
                chamber_name(chamber),
                value * 1e-6,
                min * 1e-6,
                max * 1e-6
            ),
            Fault::PressureRate {
                chamber,
                value,
                limit,
            } => write!(
                f,
                "{} pressure changing at {:.0} MPa/s, above the plausible {:.0} MPa/s (failed transducer)",
                chamber_name(chamber),
                value * 1e-6,
                limit * 1e-6
            ),
            Fault::PressureStuck {
                chamber,
                value,
                seconds,
            } => write!(
                f,
                "{} pressure frozen bit for bit at {:.3} MPa for {:.3} s, while its valve was open, its joint moved, or longer than its noise allows (stuck transducer)",
                chamber_name(chamber),
                value * 1e-6,
                seconds
            ),
            Fault::TorqueSaturated {
                joint,
                limit,
                seconds,
            } => write!(
                f,
                "joint {joint} torque command held at its limit {limit:.0} N·m for {seconds:.3} s"
            ),
            Fault::MasterKinematics(e) => write!(f, "master kinematics: {e}"),
            Fault::ToolFollowingError { value, limit } => write!(
                f,
                "tool {:.1} mm from its reference, above the limit {:.1} mm",
                value * 1e3,
                limit * 1e3
            ),
            Fault::Passivity { energy, ticks } => write!(
                f,
                "channel not passive: observed energy {energy:.3} J below zero for {ticks} ticks"
            ),
        }
    }
}
