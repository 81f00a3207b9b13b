//! The two sides: the stations of `teleop-control` driving the plants of
//! `teleop-sim` in real time (`backend = "sim"`), or a driver process
//! (`backend = "external"`, [`crate::hardware`]).

pub mod cartesian;
mod follower;
mod leader;
mod packets;

pub use follower::FollowerSim;
pub use leader::LeaderSim;

use teleop_control::scheme::passivity::{PassivityObserver, PortEnergy};

/// What `/status` shows of a passivity observer and the device port's energies.
fn passivity(o: Option<(&PassivityObserver, PortEnergy)>) -> Option<crate::bridge::Passivity> {
    o.map(|(o, port)| crate::bridge::Passivity {
        observed_j: o.observed(),
        lowest_j: o.lowest(),
        input_j: port.input,
        output_j: port.output,
    })
}
