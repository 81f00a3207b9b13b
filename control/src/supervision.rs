//! The safety stage of the stations: range checks on what is read and
//! received, and the follower's runaway supervision (following error,
//! over-speed, implausible chamber pressures, torque held in saturation).
//!
//! 000 §4.1 asks that every variable be range-checked before it is used. A
//! range check alone trips only at the end of travel: a dead or stuck pressure
//! transducer drives a force-controlled hydraulic joint at full spool until the
//! piston hits its stop. The supervisor catches such a runaway by what it does
//! to the motion and to the sensor signal, within one tick of the limit being
//! crossed. Every check is pure and allocation-free; every [`Fault`] names the
//! variable, its value with unit, and the limit it crossed.

// `!(x <= limit)` is deliberate throughout: it is true for NaN, so a
// non-finite value fails every check instead of slipping past it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::JointVector;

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
}

impl RemoteVariable {
    fn describe(self, value: f64) -> (&'static str, f64, &'static str) {
        match self {
            RemoteVariable::Position => ("position", value.to_degrees(), "deg"),
            RemoteVariable::Velocity => ("velocity", value.to_degrees(), "deg/s"),
            RemoteVariable::OperatorTorque => ("operator torque", value, "N·m"),
            RemoteVariable::ReactionTorque => ("reaction torque", value, "N·m"),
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
    /// A chamber pressure did not change at all while its valve was driven open:
    /// a stuck transducer.
    PressureStuck {
        /// Chamber.
        chamber: usize,
        /// The frozen reading (Pa).
        value: f64,
        /// How long it was frozen with the valve open (s).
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
                "{} pressure frozen at {:.3} MPa for {:.3} s while its valve was open or its joint moved (stuck transducer)",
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
        }
    }
}

/// Ranges that every variable must respect before it is used or sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits<const N: usize> {
    /// Lowest joint angle (rad).
    pub position_min: JointVector<N>,
    /// Highest joint angle (rad).
    pub position_max: JointVector<N>,
    /// Largest |velocity| (rad/s).
    pub velocity_max: JointVector<N>,
    /// Largest |torque| exchanged between the sides (N·m).
    pub torque_max: JointVector<N>,
}

impl<const N: usize> JointLimits<N> {
    /// Check measured joint angles.
    ///
    /// # Errors
    /// [`Fault::NonFiniteSensor`] or [`Fault::PositionOutOfRange`] for the first bad joint.
    pub fn check_positions(&self, q: &JointVector<N>) -> Result<(), Fault> {
        for j in 0..N {
            if !q[j].is_finite() {
                return Err(Fault::NonFiniteSensor { joint: j });
            }
            if q[j] < self.position_min[j] || q[j] > self.position_max[j] {
                return Err(Fault::PositionOutOfRange {
                    joint: j,
                    value: q[j],
                    min: self.position_min[j],
                    max: self.position_max[j],
                });
            }
        }
        Ok(())
    }

    /// Check a leader state received by the follower: position, velocity and
    /// operator torque, each against its own limit.
    ///
    /// # Errors
    /// [`Fault::InvalidRemote`] naming the first variable that failed.
    pub fn check_leader(
        &self,
        position: &JointVector<N>,
        velocity: &JointVector<N>,
        operator_torque: &JointVector<N>,
    ) -> Result<(), Fault> {
        for j in 0..N {
            let p = position[j];
            if !(p >= self.position_min[j] && p <= self.position_max[j]) {
                let limit = if p < self.position_min[j] {
                    self.position_min[j]
                } else {
                    self.position_max[j]
                };
                return Err(invalid(j, RemoteVariable::Position, p, limit));
            }
            if !(velocity[j].abs() <= self.velocity_max[j]) {
                let v = velocity[j];
                return Err(invalid(
                    j,
                    RemoteVariable::Velocity,
                    v,
                    self.velocity_max[j],
                ));
            }
            if !(operator_torque[j].abs() <= self.torque_max[j]) {
                let t = operator_torque[j];
                return Err(invalid(
                    j,
                    RemoteVariable::OperatorTorque,
                    t,
                    self.torque_max[j],
                ));
            }
        }
        Ok(())
    }

    /// Check the reaction torque `τ̂_e` received by the leader.
    ///
    /// # Errors
    /// [`Fault::InvalidRemote`] for the first joint out of range.
    pub fn check_reaction(&self, tau_e: &JointVector<N>) -> Result<(), Fault> {
        for j in 0..N {
            if !(tau_e[j].abs() <= self.torque_max[j]) {
                let t = tau_e[j];
                return Err(invalid(
                    j,
                    RemoteVariable::ReactionTorque,
                    t,
                    self.torque_max[j],
                ));
            }
        }
        Ok(())
    }
}

fn invalid(joint: usize, variable: RemoteVariable, value: f64, limit: f64) -> Fault {
    Fault::InvalidRemote {
        joint,
        variable,
        value,
        limit,
    }
}

/// Limits of the follower's runaway supervision (SI).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunawayLimits<const N: usize> {
    /// Largest `|x − x_m|` (rad).
    pub following_error: JointVector<N>,
    /// Largest follower joint speed `|Δx/Δt|` between two encoder readings (rad/s).
    pub velocity: JointVector<N>,
    /// Lowest plausible chamber pressure (Pa): below tank, a dead transducer.
    pub pressure_min: f64,
    /// Highest plausible chamber pressure (Pa): above supply, a failed transducer.
    pub pressure_max: f64,
    /// Fastest plausible change of a chamber pressure (Pa/s).
    pub pressure_rate: f64,
    /// A reading unchanged for this long while its valve is open is stuck (s).
    pub stuck_time: f64,
    /// "Working" for the stuck check: `|spool|` at least this (normalised, 0..1) ...
    pub stuck_spool: f64,
    /// ... or its joint moving at least this fast on average over the freeze (rad/s).
    pub stuck_velocity: f64,
    /// The torque command may stay at its limit this long (s).
    pub saturation_time: f64,
}

/// Per-tick supervision of the follower: pure, allocation-free, one state per
/// chamber and joint. [`reset`](Self::reset) when teleoperation (re)starts.
#[derive(Debug, Clone)]
pub struct RunawaySupervisor<const N: usize, const C: usize> {
    limits: RunawayLimits<N>,
    last_pressure: [f64; C],
    frozen_for: [f64; C],
    /// How long the reading has been frozen with its valve open (s), and
    /// the joint angle (rad) when the freeze began, per chamber.
    frozen_open_for: [f64; C],
    frozen_at: [f64; C],
    saturated_for: [f64; N],
    primed: bool,
    last_position: JointVector<N>,
    velocity: JointVector<N>,
    moved: bool,
}

impl<const N: usize, const C: usize> RunawaySupervisor<N, C> {
    /// A supervisor with `limits`.
    pub fn new(limits: RunawayLimits<N>) -> Self {
        Self {
            limits,
            last_pressure: [0.0; C],
            frozen_for: [0.0; C],
            frozen_open_for: [0.0; C],
            frozen_at: [0.0; C],
            saturated_for: [0.0; N],
            primed: false,
            last_position: JointVector::zeros(),
            velocity: JointVector::zeros(),
            moved: false,
        }
    }

    /// The limits in force.
    pub fn limits(&self) -> &RunawayLimits<N> {
        &self.limits
    }

    /// Forget history (the next pressure sample has no predecessor).
    pub fn reset(&mut self) {
        self.primed = false;
        self.moved = false;
        self.velocity = JointVector::zeros();
        self.frozen_for = [0.0; C];
        self.frozen_open_for = [0.0; C];
        self.saturated_for = [0.0; N];
    }

    /// The joint speeds measured at the last [`check_motion`](Self::check_motion) (rad/s).
    pub fn velocity(&self) -> &JointVector<N> {
        &self.velocity
    }

    /// Check the chamber pressures (Pa) read this tick, `dt` (s) of true time
    /// since the previous reading, with the previous tick's spool command and
    /// this tick's angle (rad) of each cylinder's joint (`[c / 2]` for chamber
    /// `c`). A reading frozen bit for bit for the stuck time is stuck if its
    /// valve was open all along, or if its joint moved at the stuck speed on
    /// average meanwhile: a working transducer cannot hold still then.
    ///
    /// # Errors
    /// The first of [`Fault::NonFiniteSensor`], [`Fault::PressureOutOfRange`],
    /// [`Fault::PressureRate`] or [`Fault::PressureStuck`] that applies.
    pub fn check_pressures(
        &mut self,
        p: &[f64; C],
        spool: &[f64],
        joint_angle: &[f64],
        dt: f64,
    ) -> Result<(), Fault> {
        let l = &self.limits;
        for (c, &v) in p.iter().enumerate() {
            if !v.is_finite() {
                return Err(Fault::NonFiniteSensor { joint: 3 + c });
            }
            if v < l.pressure_min || v > l.pressure_max {
                return Err(Fault::PressureOutOfRange {
                    chamber: c,
                    value: v,
                    min: l.pressure_min,
                    max: l.pressure_max,
                });
            }
        }
        if self.primed && dt > 0.0 {
            for (c, &v) in p.iter().enumerate() {
                let rate = (v - self.last_pressure[c]) / dt;
                if rate.abs() > l.pressure_rate {
                    return Err(Fault::PressureRate {
                        chamber: c,
                        value: rate,
                        limit: l.pressure_rate,
                    });
                }
                let open = spool.get(c / 2).is_some_and(|s| s.abs() >= l.stuck_spool);
                let angle = joint_angle.get(c / 2).copied().unwrap_or(0.0);
                if v == self.last_pressure[c] {
                    if self.frozen_for[c] == 0.0 {
                        self.frozen_at[c] = angle;
                    }
                    self.frozen_for[c] += dt;
                    self.frozen_open_for[c] = if open {
                        self.frozen_open_for[c] + dt
                    } else {
                        0.0
                    };
                } else {
                    self.frozen_for[c] = 0.0;
                    self.frozen_open_for[c] = 0.0;
                }
                let moved = (angle - self.frozen_at[c]).abs();
                let stuck = self.frozen_open_for[c] > l.stuck_time
                    || (self.frozen_for[c] > l.stuck_time
                        && moved >= l.stuck_velocity * self.frozen_for[c]);
                if stuck {
                    return Err(Fault::PressureStuck {
                        chamber: c,
                        value: v,
                        seconds: self.frozen_for[c],
                    });
                }
            }
        }
        self.last_pressure = *p;
        self.primed = true;
        Ok(())
    }

    /// Check the motion: following error `x − x_m` (rad), and the speed
    /// measured from this and the previous encoder reading, `elapsed` (s) of
    /// true time apart. The encoders, not the observer: after a late tick the
    /// observer's estimate overshoots while it catches up, the encoders do not.
    ///
    /// # Errors
    /// [`Fault::FollowingError`] or [`Fault::Overspeed`] for the first joint over its limit.
    pub fn check_motion(
        &mut self,
        position: &JointVector<N>,
        leader_position: &JointVector<N>,
        elapsed: f64,
    ) -> Result<(), Fault> {
        if self.moved && elapsed > 0.0 {
            self.velocity = (position - self.last_position) / elapsed;
        }
        self.last_position = *position;
        self.moved = true;
        let velocity = &self.velocity;
        let l = &self.limits;
        for j in 0..N {
            let e = position[j] - leader_position[j];
            if !(e.abs() <= l.following_error[j]) {
                return Err(Fault::FollowingError {
                    joint: j,
                    value: e,
                    limit: l.following_error[j],
                });
            }
            if !(velocity[j].abs() <= l.velocity[j]) {
                return Err(Fault::Overspeed {
                    joint: j,
                    value: velocity[j],
                    limit: l.velocity[j],
                });
            }
        }
        Ok(())
    }

    /// Check how long each joint's torque command (N·m) has sat at its limit (N·m).
    ///
    /// # Errors
    /// [`Fault::TorqueSaturated`] once a joint stays saturated past the allowed time.
    pub fn check_saturation(
        &mut self,
        torque: &JointVector<N>,
        torque_limit: &JointVector<N>,
        dt: f64,
    ) -> Result<(), Fault> {
        for j in 0..N {
            let at_limit = torque[j].abs() >= torque_limit[j] * (1.0 - 1e-9);
            self.saturated_for[j] = if at_limit {
                self.saturated_for[j] + dt
            } else {
                0.0
            };
            if self.saturated_for[j] > self.limits.saturation_time {
                return Err(Fault::TorqueSaturated {
                    joint: j,
                    limit: torque_limit[j],
                    seconds: self.saturated_for[j],
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector1;

    fn sup() -> RunawaySupervisor<1, 2> {
        RunawaySupervisor::new(RunawayLimits {
            following_error: Vector1::new(0.1),
            velocity: Vector1::new(1.0),
            pressure_min: 0.0,
            pressure_max: 20e6,
            pressure_rate: 1e9,
            stuck_time: 0.05,
            stuck_spool: 0.2,
            stuck_velocity: 0.02,
            saturation_time: 0.1,
        })
    }

    #[test]
    fn pressure_band_rate_and_stuck() {
        let mut s = sup();
        let dt = 1e-3;
        s.check_pressures(&[5e6, 3e6], &[0.0], &[0.0], dt).unwrap();
        // 0.5 MPa in 1 ms is 500 MPa/s: plausible
        s.check_pressures(&[5.5e6, 3e6], &[0.0], &[0.0], dt)
            .unwrap();
        // a dead transducer drops to 0 in one tick: 5500 MPa/s
        let e = s
            .check_pressures(&[0.0, 3e6], &[0.0], &[0.0], dt)
            .unwrap_err();
        assert!(matches!(e, Fault::PressureRate { chamber: 0, .. }), "{e}");
        assert!(e.to_string().contains("MPa/s"), "{e}");
        let e = s
            .check_pressures(&[-1.0, 3e6], &[0.0], &[0.0], dt)
            .unwrap_err();
        assert!(
            matches!(e, Fault::PressureOutOfRange { chamber: 0, .. }),
            "{e}"
        );
        // frozen with the valve closed is fine; with the valve open it is stuck
        let mut s = sup();
        for _ in 0..200 {
            s.check_pressures(&[5e6, 3e6], &[0.0], &[0.0], dt).unwrap();
        }
        let mut stuck = None;
        for i in 0..200 {
            if let Err(e) = s.check_pressures(&[5e6, 3e6], &[0.5], &[0.0], dt) {
                stuck = Some((i, e));
                break;
            }
        }
        let (i, e) = stuck.expect("stuck transducer not detected");
        assert!((49..=52).contains(&i), "after {i} ticks");
        assert!(matches!(e, Fault::PressureStuck { chamber: 0, .. }), "{e}");
        // valve shut, but the joint moves at 1 rad/s: the reading must change
        let mut s = sup();
        let mut stuck = None;
        for i in 0..200 {
            let q = f64::from(i) * 1e-3;
            if let Err(e) = s.check_pressures(&[5e6, 3e6], &[0.0], &[q], dt) {
                stuck = Some((i, e));
                break;
            }
        }
        let (i, e) = stuck.expect("stuck transducer on a moving joint not detected");
        assert!((49..=53).contains(&i), "after {i} ticks: {e}");
    }

    #[test]
    fn following_error_overspeed_and_saturation() {
        let mut s = sup();
        let z = Vector1::new(0.0);
        s.check_motion(&Vector1::new(0.05), &z, 1e-3).unwrap();
        // 0.5 rad/s measured over 10 ms: fine
        s.check_motion(&Vector1::new(0.055), &z, 1e-2).unwrap();
        assert!((s.velocity()[0] - 0.5).abs() < 1e-9);
        let e = s.check_motion(&Vector1::new(0.15), &z, 1.0).unwrap_err();
        assert!(e.to_string().contains("following error 8.59 deg"), "{e}");
        // -1.5 rad/s: 1.5 mrad back in 1 ms
        s.check_motion(&Vector1::new(0.0015), &z, 1.0).unwrap();
        let e = s.check_motion(&z, &z, 1e-3).unwrap_err();
        assert!(matches!(e, Fault::Overspeed { .. }), "{e}");
        let e = s
            .check_motion(&Vector1::new(f64::NAN), &z, 1.0)
            .unwrap_err();
        assert!(matches!(e, Fault::FollowingError { .. }), "{e}");
        let lim = Vector1::new(100.0);
        for _ in 0..95 {
            s.check_saturation(&Vector1::new(100.0), &lim, 1e-3)
                .unwrap();
        }
        let more = (0..10)
            .position(|_| {
                s.check_saturation(&Vector1::new(-100.0), &lim, 1e-3)
                    .is_err()
            })
            .expect("saturation held past 100 ms not detected");
        assert!(more <= 6, "{more}");
        s.check_saturation(&Vector1::new(50.0), &lim, 1e-3).unwrap();
    }

    #[test]
    fn remote_faults_name_the_variable() {
        let l = JointLimits::<1> {
            position_min: Vector1::new(-1.0),
            position_max: Vector1::new(1.0),
            velocity_max: Vector1::new(5.0),
            torque_max: Vector1::new(500.0),
        };
        let ok = Vector1::new(0.5);
        let e = l
            .check_leader(&ok, &Vector1::new(9.0), &Vector1::new(0.0))
            .unwrap_err();
        assert!(
            e.to_string().starts_with("invalid velocity 515.6620 deg/s"),
            "{e}"
        );
        let e = l
            .check_leader(&ok, &Vector1::new(0.0), &Vector1::new(f64::NAN))
            .unwrap_err();
        assert!(e.to_string().contains("operator torque NaN N·m"), "{e}");
        let e = l.check_reaction(&Vector1::new(-600.0)).unwrap_err();
        assert!(
            e.to_string().contains("reaction torque -600.0000 N·m"),
            "{e}"
        );
        assert!(l
            .check_leader(&Vector1::new(2.0), &ok, &ok)
            .unwrap_err()
            .to_string()
            .contains("position 114.5916 deg"));
    }
}
