//! The session parameters both sides must share, exchanged in the first
//! sealed frame of each direction and compared key by key (`PROTOCOL.md` §3.5).
//!
//! The follower's feed-forward uses the leader's target impedance and force
//! gain (eq 41 of 000), both integrate with the same control period, and both
//! watch the link with the same watchdog: a difference here is a silent
//! control error, so the handshake refuses it and names the key.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// What both sides must agree on (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SessionParameters {
    /// Control period (µs).
    pub period_us: u32,
    /// Number of joints in the state frames.
    pub joints: u8,
    /// Link watchdog both sides apply (ms).
    pub watchdog_ms: u32,
    /// Force-reflection gain `k_f` (leader N·m per follower N·m).
    pub force_gain: [f64; 3],
    /// Target inertia `J_d` (kg·m²).
    pub target_inertia: [f64; 3],
    /// Target damping `B_d` (N·m·s/rad).
    pub target_damping: [f64; 3],
    /// Target stiffness `K` (N·m/rad).
    pub target_stiffness: [f64; 3],
    /// The bilateral scheme, as its index in [`SCHEMES`].
    pub scheme: u8,
    /// The schemes' coupling stiffness `K_p` (N·m/rad): PEB's equal gains
    /// at both ends (eq 1.3 of 001), four-channel's motion channels.
    pub coupling_kp: [f64; 3],
    /// The coupling damping `K_d` (N·m·s/rad).
    pub coupling_kd: [f64; 3],
    /// Wave impedance `b` (N·m·s/rad): the wave transforms at both ends
    /// must share it for the channel to be passive.
    pub wave_impedance: [f64; 3],
    /// How the session's state frames travel, as its index in
    /// [`TRANSPORTS`]: 0 all on the TCP stream, 1 states in UDP datagrams
    /// (`PROTOCOL.md` §9).
    pub transport: u8,
    /// The follower robot and leader device, as its index in [`SYSTEMS`]:
    /// 0 the 3-DOF hydraulic arm with its 3-joint leader device (000), 1 the
    /// CRS A465 with the twin pantograph (001), whose state frames are the
    /// Cartesian ones (`PROTOCOL.md` §2.2). Each side derives it from its
    /// own key (the follower's `robot`, the leader's `device`).
    pub system: u8,
}

/// The transport names, in the order of their codes in
/// [`SessionParameters::transport`] (`link.transport`).
pub const TRANSPORTS: [&str; 2] = ["tcp", "udp"];

/// [`SessionParameters::transport`] of a session whose states travel in datagrams.
pub const TRANSPORT_UDP: u8 = 1;

/// The scheme names, in the order of their codes in
/// [`SessionParameters::scheme`] (`PROTOCOL.md` §3.5).
pub const SCHEMES: [&str; 8] = [
    "tsmcspo-impedance",
    "peb",
    "kfb",
    "four-channel",
    "wave",
    "wave-integral",
    "csm",
    "model-mediated",
];

/// The systems, in the order of their codes in
/// [`SessionParameters::system`]: `(robot, device)` as the configurations
/// name them.
pub const SYSTEMS: [(&str, &str); 2] = [
    ("hydraulic-3dof", "leader-3dof"),
    ("crs-a465", "twin-pantograph"),
];

/// [`SessionParameters::system`] of 001's CRS A465 with the twin pantograph.
pub const SYSTEM_CRS_A465: u8 = 1;

/// A value of a parameter, as a mismatch shows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// A number, in the configuration's unit.
    Number(f64),
    /// A scheme code ([`SCHEMES`]).
    Scheme(u8),
    /// A transport code ([`TRANSPORTS`]).
    Transport(u8),
    /// A system code ([`SYSTEMS`]).
    System(u8),
}

impl core::fmt::Display for Value {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Value::Number(x) => write!(f, "{x}"),
            Value::Scheme(c) => match SCHEMES.get(usize::from(c)) {
                Some(name) => write!(f, "\"{name}\""),
                None => write!(f, "unknown scheme {c}"),
            },
            Value::Transport(c) => match TRANSPORTS.get(usize::from(c)) {
                Some(name) => write!(f, "\"{name}\""),
                None => write!(f, "unknown transport {c}"),
            },
            Value::System(c) => match SYSTEMS.get(usize::from(c)) {
                Some((robot, device)) => {
                    write!(f, "robot \"{robot}\" with device \"{device}\"")
                }
                None => write!(f, "unknown system {c}"),
            },
        }
    }
}

/// The first key at which two parameter sets differ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mismatch {
    /// Configuration key (`run.period_ms`, `leader.force_gain`, …).
    pub key: &'static str,
    /// Joint index for per-joint keys.
    pub joint: Option<u8>,
    /// Our value, in the configuration's unit.
    pub ours: Value,
    /// The peer's value.
    pub theirs: Value,
}

impl core::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "`{}`", self.key)?;
        if let Some(j) = self.joint {
            write!(f, "[{j}]")?;
        }
        write!(
            f,
            " differs: {} here, {} on the peer",
            self.ours, self.theirs
        )
    }
}

impl SessionParameters {
    /// SHA-256 of the canonical postcard encoding (minimal varints), the
    /// digest the handshake binds (`PROTOCOL.md` §3.5): a receiver computes
    /// it from the values it decoded, never from the bytes it received.
    pub fn digest(&self) -> [u8; 32] {
        Sha256::digest(self.canonical()).into()
    }

    /// The canonical postcard encoding (minimal varints) that
    /// [`Self::digest`] hashes: 5 + 1 + 5 + 21 × 8 + 1 + 1 + 1 bytes at most.
    pub fn canonical(&self) -> Vec<u8> {
        let mut buf = [0u8; 256];
        postcard::to_slice(self, &mut buf).map_or_else(|_| Vec::new(), |b| b.to_vec())
    }

    /// The first difference from `theirs`, if any. Floats compare exactly:
    /// both sides read them from the same configuration text.
    pub fn first_difference(&self, theirs: &Self) -> Option<Mismatch> {
        let scalar = |key, a: f64, b: f64| {
            (a != b).then_some(Mismatch {
                key,
                joint: None,
                ours: Value::Number(a),
                theirs: Value::Number(b),
            })
        };
        let vector = |key, a: &[f64; 3], b: &[f64; 3]| {
            (0..3).find(|&j| a[j] != b[j]).map(|j| Mismatch {
                key,
                joint: Some(j as u8),
                ours: Value::Number(a[j]),
                theirs: Value::Number(b[j]),
            })
        };
        let scheme = (self.scheme != theirs.scheme).then_some(Mismatch {
            key: "scheme",
            joint: None,
            ours: Value::Scheme(self.scheme),
            theirs: Value::Scheme(theirs.scheme),
        });
        let system = (self.system != theirs.system).then_some(Mismatch {
            key: "robot / device",
            joint: None,
            ours: Value::System(self.system),
            theirs: Value::System(theirs.system),
        });
        scalar(
            "run.period_ms",
            f64::from(self.period_us) * 1e-3,
            f64::from(theirs.period_us) * 1e-3,
        )
        .or(system)
        .or_else(|| scalar("joints", self.joints.into(), theirs.joints.into()))
        .or_else(|| {
            scalar(
                "link.watchdog_ms",
                self.watchdog_ms.into(),
                theirs.watchdog_ms.into(),
            )
        })
        .or_else(|| vector("leader.force_gain", &self.force_gain, &theirs.force_gain))
        .or_else(|| {
            vector(
                "leader.target_inertia",
                &self.target_inertia,
                &theirs.target_inertia,
            )
        })
        .or_else(|| {
            vector(
                "leader.target_damping",
                &self.target_damping,
                &theirs.target_damping,
            )
        })
        .or_else(|| {
            vector(
                "leader.target_stiffness",
                &self.target_stiffness,
                &theirs.target_stiffness,
            )
        })
        .or(scheme)
        .or_else(|| vector("schemes.kp", &self.coupling_kp, &theirs.coupling_kp))
        .or_else(|| vector("schemes.kd", &self.coupling_kd, &theirs.coupling_kd))
        .or_else(|| {
            vector(
                "schemes.wave.impedance",
                &self.wave_impedance,
                &theirs.wave_impedance,
            )
        })
        .or_else(|| {
            (self.transport != theirs.transport).then_some(Mismatch {
                key: "link.transport",
                joint: None,
                ours: Value::Transport(self.transport),
                theirs: Value::Transport(theirs.transport),
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn example() -> SessionParameters {
        SessionParameters {
            period_us: 1000,
            joints: 3,
            watchdog_ms: 50,
            force_gain: [0.02; 3],
            target_inertia: [0.06, 0.06, 0.04],
            target_damping: [0.8, 0.8, 0.5],
            target_stiffness: [0.5; 3],
            scheme: 0,
            coupling_kp: [100.0; 3],
            coupling_kd: [10.0; 3],
            wave_impedance: [10.0; 3],
            transport: 0,
            system: 0,
        }
    }

    #[test]
    fn names_the_first_differing_key_with_both_values() {
        let a = example();
        assert_eq!(a.first_difference(&a), None);
        let mut b = a;
        b.force_gain[1] = 0.03;
        let m = a.first_difference(&b).unwrap();
        assert_eq!(
            m.to_string(),
            "`leader.force_gain`[1] differs: 0.02 here, 0.03 on the peer"
        );
        assert_ne!(a.digest(), b.digest());
        let mut c = a;
        c.period_us = 2000;
        assert_eq!(
            a.first_difference(&c).unwrap().to_string(),
            "`run.period_ms` differs: 1 here, 2 on the peer"
        );
        let mut d = a;
        d.scheme = 4;
        assert_eq!(
            a.first_difference(&d).unwrap().to_string(),
            "`scheme` differs: \"tsmcspo-impedance\" here, \"wave\" on the peer"
        );
        assert_ne!(a.digest(), d.digest());
        let mut e = a;
        e.transport = TRANSPORT_UDP;
        assert_eq!(
            a.first_difference(&e).unwrap().to_string(),
            "`link.transport` differs: \"tcp\" here, \"udp\" on the peer"
        );
        assert_ne!(a.digest(), e.digest());
        let mut f = a;
        f.system = SYSTEM_CRS_A465;
        f.joints = 6;
        assert_eq!(
            a.first_difference(&f).unwrap().to_string(),
            "`robot / device` differs: robot \"hydraulic-3dof\" with device \"leader-3dof\" here, robot \"crs-a465\" with device \"twin-pantograph\" on the peer"
        );
        assert_ne!(a.digest(), f.digest());
    }
}
