//! The scheme packets of `teleop-control` and the state frames of
//! `teleop-protocol`, both ways (`PROTOCOL.md` §2).

use crate::assemble::v3;
use teleop_control::scheme::bilateral::{Downlink, Uplink};
use teleop_control::scheme::model_mediated::JointContact;
use teleop_protocol::message::{FollowerState, LeaderState, SchemeData};

/// The downlink a leader state carries.
pub fn downlink(s: &LeaderState) -> Downlink<3> {
    Downlink {
        index: s.scheme.index,
        position: v3(s.positions),
        velocity: v3(s.velocities),
        operator_torque: v3(s.operator_torque),
        wave: v3(s.scheme.wave),
        wave_energy: v3(s.scheme.wave_energy),
        energy_in: s.scheme.energy_in,
    }
}

/// The uplink a follower state carries.
pub fn uplink(s: &FollowerState) -> Uplink<3> {
    let d = &s.scheme;
    Uplink {
        index: d.index,
        position: v3(s.positions),
        velocity: v3(d.velocity),
        reaction_torque: v3(s.reaction_torque),
        wave: v3(d.wave),
        wave_energy: v3(d.wave_energy),
        contact: [0, 1, 2].map(|j| JointContact {
            active: d.contact_side[j] != 0,
            stiffness: d.contact_stiffness[j],
            surface: d.contact_surface[j],
            side: f64::from(d.contact_side[j]),
        }),
        energy_in: d.energy_in,
    }
}

/// The scheme data of a downlink (the leader's velocity travels in
/// `velocities`).
pub fn leader_data(p: &Downlink<3>) -> SchemeData {
    SchemeData {
        index: p.index,
        wave: p.wave.into(),
        wave_energy: p.wave_energy.into(),
        energy_in: p.energy_in,
        ..SchemeData::default()
    }
}

/// The scheme data of an uplink.
pub fn follower_data(p: &Uplink<3>) -> SchemeData {
    let side = |c: &JointContact| {
        if !c.active {
            0
        } else if c.side < 0.0 {
            -1
        } else {
            1
        }
    };
    SchemeData {
        index: p.index,
        velocity: p.velocity.into(),
        wave: p.wave.into(),
        wave_energy: p.wave_energy.into(),
        energy_in: p.energy_in,
        contact_stiffness: p.contact.map(|c| c.stiffness),
        contact_surface: p.contact.map(|c| c.surface),
        contact_side: p.contact.each_ref().map(side),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn an_uplink_survives_the_frame() {
        let mut p = Uplink::at_rest(Vector3::new(0.1, 0.2, 0.3));
        p.index = 9;
        p.velocity = Vector3::new(1.0, 2.0, 3.0);
        p.reaction_torque = Vector3::new(-4.0, 5.0, 6.0);
        p.wave = Vector3::new(0.5, -0.5, 0.25);
        p.wave_energy = Vector3::new(1.0, 2.0, 3.0);
        p.energy_in = 7.5;
        p.contact[2] = JointContact {
            active: true,
            stiffness: 1e4,
            surface: 0.7,
            side: -1.0,
        };
        let frame = FollowerState {
            time_us: 0,
            echo_time_us: 0,
            echo_delay_us: 0,
            positions: p.position.into(),
            perturbation: [0.0; 3],
            reaction_torque: p.reaction_torque.into(),
            amplifiers: true,
            read: true,
            scheme: follower_data(&p),
        };
        assert_eq!(uplink(&frame), p);
    }
}
