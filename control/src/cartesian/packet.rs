//! The two packets of Cartesian teleoperation (001 Figures 4.2 and 4.5:
//! position and orientation down, force up). Plain values, so a link can
//! delay, drop or serialise them.

use super::Twist;
use nalgebra::Isometry3;

/// Master to slave, every fast tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DownPacket {
    /// Master tick that produced it (for staleness checks and logs).
    pub tick: u64,
    /// The handle's pose `⁰₈T` in the master's base frame (m).
    pub pose: Isometry3<f64>,
    /// The handle's twist `[v; ω]` (m/s, rad/s, master base frame), from
    /// the filtered joint rates through `J`.
    pub twist: Twist,
    /// The clutch push-button on the handle.
    pub button: bool,
    /// The master's outgoing wave `u_m` (√W per DOF, eq 4.4 of 001) under
    /// [`super::scheme::CartesianScheme::Wave`]; zero otherwise.
    pub wave: Twist,
}

/// Slave to master, every fast tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpPacket {
    /// Slave tick that produced it.
    pub tick: u64,
    /// The wrench on the slave's tool to reflect, `[f; m]` (N, N·m, base
    /// frame: the clutch maps the master's motion in the shared base frame).
    /// Zero while the slave is not following. Under
    /// [`super::scheme::CartesianScheme::Peb`] and `Wave` it is `−F_s`, the
    /// reverse of the slave controller's force (001's `F_md = −F_s`); under
    /// `Kfb` the wrist sensor's reading.
    pub wrench: Twist,
    /// Whether the slave is following the master (clutch engaged).
    pub engaged: bool,
    /// The slave's outgoing wave `u_s` (√W per DOF, eq 4.5 of 001) under
    /// [`super::scheme::CartesianScheme::Wave`]; zero otherwise.
    pub wave: Twist,
}

impl UpPacket {
    /// Nothing to reflect (before the first packet, or after a fault).
    pub fn idle() -> Self {
        Self {
            tick: 0,
            wrench: Twist::zeros(),
            engaged: false,
            wave: Twist::zeros(),
        }
    }
}
