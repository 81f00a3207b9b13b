//! What crosses the link each tick: a superset of what every scheme sends
//! (each uses its part, the rest stays zero). The wire format is
//! `LeaderState`/`FollowerState` of `PROTOCOL.md` §2.

use crate::scheme::model_mediated::JointContact;
use crate::JointVector;

/// Leader → follower (SI; torques in the leader's N·m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Downlink<const N: usize> {
    /// The sender's tick number, from 1 (0: nothing received yet); the CSM
    /// time index. A receiver keeps the packet with the highest index.
    pub index: u64,
    /// Leader position `x_m` (rad).
    pub position: JointVector<N>,
    /// Leader velocity (rad/s): the observer's `x̂̇1` under
    /// `tsmcspo-impedance`, the filtered encoder rate otherwise.
    pub velocity: JointVector<N>,
    /// Estimated operator torque `τ̂_h` (N·m).
    pub operator_torque: JointVector<N>,
    /// Wave data: the filtered wave `u_m` (√W) under `wave`, its integral
    /// `∫u_m dt` (√W·s) under `wave-integral`, the sum `Σ u_m` (√W) under `csm`.
    pub wave: JointVector<N>,
    /// `∫½u_m² dt` (J) under `wave-integral`, zero otherwise.
    pub wave_energy: JointVector<N>,
    /// Energy the leader has put into the channel (J), for the follower's
    /// passivity observer: on a wave channel the energy `∫½u_mᵀu_m dt` of
    /// the waves sent, otherwise what its device put in through its port.
    pub energy_in: f64,
}

/// Follower → leader (SI; torques in the follower's N·m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Uplink<const N: usize> {
    /// As [`Downlink::index`].
    pub index: u64,
    /// Follower position (rad).
    pub position: JointVector<N>,
    /// Follower velocity (rad/s): the observer's `x̂2` under
    /// `tsmcspo-impedance`, the filtered encoder rate otherwise.
    pub velocity: JointVector<N>,
    /// Reaction torque the leader reflects (N·m): the SPO's `τ̂_e`, or
    /// under `kfb` the force/torque sensor's.
    pub reaction_torque: JointVector<N>,
    /// As [`Downlink::wave`], for `u_s`.
    pub wave: JointVector<N>,
    /// As [`Downlink::wave_energy`].
    pub wave_energy: JointVector<N>,
    /// The fitted contact model (model-mediated), inactive otherwise.
    pub contact: [JointContact; N],
    /// As [`Downlink::energy_in`], for the leader's observer.
    pub energy_in: f64,
}

impl<const N: usize> Downlink<N> {
    /// The leader at rest at `position` (rad): what the follower holds until
    /// a first packet arrives.
    pub fn at_rest(position: JointVector<N>) -> Self {
        Self {
            index: 0,
            position,
            velocity: JointVector::zeros(),
            operator_torque: JointVector::zeros(),
            wave: JointVector::zeros(),
            wave_energy: JointVector::zeros(),
            energy_in: 0.0,
        }
    }
}

impl<const N: usize> Uplink<N> {
    /// The follower at rest at `position` (rad), out of contact.
    pub fn at_rest(position: JointVector<N>) -> Self {
        Self {
            index: 0,
            position,
            velocity: JointVector::zeros(),
            reaction_torque: JointVector::zeros(),
            wave: JointVector::zeros(),
            wave_energy: JointVector::zeros(),
            contact: [JointContact::default(); N],
            energy_in: 0.0,
        }
    }
}
