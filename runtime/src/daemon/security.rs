//! The link's protocol configuration from the daemon configuration: keys,
//! the admission table, the downgrade rules of puzzle-only mode, the range
//! limits and the parameters compared in the handshake.

use super::DaemonError;
use crate::assemble::joint_limits;
use crate::bridge::LinkAuth;
use crate::config::{AuthConfig, SimConfig};
use crate::keyfile;
use std::net::SocketAddr;
use teleop_protocol::auth::{Follower, Followers};
use teleop_protocol::keys::{PrivateKey, PublicKey};
use teleop_protocol::message::{AuthMode, Role};
use teleop_protocol::session::Config;
use teleop_protocol::validity::Limits;
use tracing::{info, warn};

/// Whether every address `addr` (an IP address or a host name, with its
/// port) resolves to is a loopback address; a name that does not resolve is not.
fn is_loopback(addr: &str) -> bool {
    use std::net::ToSocketAddrs;
    match addr.to_socket_addrs() {
        Ok(all) => {
            let all: Vec<SocketAddr> = all.collect();
            !all.is_empty() && all.iter().all(|a| a.ip().is_loopback())
        }
        Err(_) => false,
    }
}

/// The link's keys and admission table from the configuration, with the
/// downgrade rules of puzzle-only mode; logs the mode at every start and
/// returns what `/status` shows of it.
fn link_security(
    cfg: &SimConfig,
    file: &str,
    role: Role,
) -> Result<(Option<PrivateKey>, Option<PublicKey>, Followers, LinkAuth), DaemonError> {
    let side = if role == Role::Leader {
        "leader"
    } else {
        "follower"
    };
    let (ld, fd) = (&cfg.leader_daemon, &cfg.follower_daemon);
    let names = |with_keys: bool| Followers {
        allowed: ld
            .followers
            .iter()
            .map(|(name, k)| Follower {
                name: name.clone(),
                key: if with_keys { PublicKey::parse(k) } else { None },
            })
            .collect(),
        revoked: ld
            .revoked_keys
            .iter()
            .filter_map(|k| PublicKey::parse(k))
            .collect(),
    };
    if role == Role::Leader && ld.followers.is_empty() {
        return Err(DaemonError::NoFollowers { file: file.into() });
    }
    if cfg.link.auth == AuthConfig::PuzzleOnly {
        let (key, addr) = match role {
            Role::Leader => ("leader_daemon.listen", &ld.listen),
            Role::Follower => ("follower_daemon.connect", &fd.connect),
        };
        if !is_loopback(addr) && !cfg.link.allow_unauthenticated {
            return Err(DaemonError::Unauthenticated {
                file: file.into(),
                key,
                addr: addr.clone(),
            });
        }
        let warning = "link.auth = \"puzzle-only\": the link is NOT authenticated and NOT encrypted; anyone who can reach it and knows the bit-reversal rule can connect, read and inject states";
        warn!(
            side,
            event = "auth",
            allow_unauthenticated = cfg.link.allow_unauthenticated,
            "{warning}"
        );
        let status = LinkAuth {
            mode: "puzzle-only",
            authenticated: false,
            public_key: None,
            warning: Some(warning.into()),
        };
        return Ok((None, None, names(false), status));
    }
    let (key_name, path) = cfg.private_key_file(role == Role::Leader);
    let identity = match role {
        Role::Leader => "leader",
        Role::Follower => fd.identity.as_str(),
    };
    let key = match keyfile::load(&path) {
        Ok(k) => k,
        Err(keyfile::KeyFileError::Io { source, .. })
            if source.kind() == std::io::ErrorKind::NotFound =>
        {
            return Err(DaemonError::NoKey {
                file: file.into(),
                key: key_name,
                path: path.display().to_string(),
                configured: match role {
                    Role::Leader => ld.private_key_file.is_some(),
                    Role::Follower => fd.private_key_file.is_some(),
                },
                identity: identity.into(),
            })
        }
        Err(e) => return Err(e.into()),
    };
    let pinned = match role {
        Role::Leader => None,
        Role::Follower => Some(
            fd.leader_public_key
                .as_deref()
                .and_then(PublicKey::parse)
                .ok_or_else(|| DaemonError::NoLeaderKey { file: file.into() })?,
        ),
    };
    info!(side, event = "auth", mode = "keyed", noise = teleop_protocol::noise::PARAMS, public_key = %key.public(), leader_key = ?pinned, "link: Noise channel, this host's public key {}", key.public());
    let status = LinkAuth {
        mode: "keyed",
        authenticated: true,
        public_key: Some(key.public().to_string()),
        warning: None,
    };
    Ok((Some(key), pinned, names(true), status))
}

pub(super) fn protocol_config(
    cfg: &SimConfig,
    file: &str,
    role: Role,
) -> Result<(Config, LinkAuth), DaemonError> {
    let (static_key, leader_key, followers, status) = link_security(cfg, file, role)?;
    let config = Config {
        role,
        auth: match cfg.link.auth {
            AuthConfig::Keyed => AuthMode::Keyed,
            AuthConfig::PuzzleOnly => AuthMode::PuzzleOnly,
        },
        static_key,
        leader_key,
        identity: cfg.follower_daemon.identity.clone(),
        followers,
        watchdog_us: (cfg.watchdog_ms() * 1e3) as u64,
        handshake_timeout_us: (cfg.link.handshake_timeout_ms * 1e3) as u64,
        max_rejected_streak: cfg.link.max_rejected_streak,
        max_invalid_streak: cfg.link.max_invalid_streak,
        limits: state_limits(cfg),
        parameters: session_parameters(cfg, role),
    };
    Ok((config, status))
}

/// The ranges every state is checked against before it is sent and after
/// it is received (`PROTOCOL.md` §2.2, §5): the system-0 joints within
/// [`joint_limits`] (the nominal cylinders' travel plus 2°, the base
/// ±200°), 5 rad/s, 500 N·m of operator torque, twice the largest
/// follower torque limit of reaction torque, 10⁶ rad/s² of perturbation,
/// energies growing at most at [`energy_rate_max`]; the system-1 states
/// within [`cartesian_limits`]. `teleop params` prints them.
pub fn state_limits(cfg: &SimConfig) -> Limits {
    let jl = joint_limits(cfg, 0.0);
    let max_torque = cfg
        .follower
        .torque_limit
        .iter()
        .fold(0.0f64, |a, &b| a.max(b));
    let (velocity, torque) = (jl.velocity_max[0], 2.0 * max_torque);
    Limits {
        position_min: jl.position_min.into(),
        position_max: jl.position_max.into(),
        velocity_max: velocity,
        operator_torque_max: 500.0,
        reaction_torque_max: torque,
        perturbation_max: 1e6,
        energy_rate_max: energy_rate_max(cfg, velocity, torque),
        cartesian: cartesian_limits(cfg),
    }
}

/// The fastest the scheme's energies can grow (W): over the three joints,
/// the larger of a port's power `τ v` and a wave's `½u² = (b v + τ)²/(4b)`
/// (`u = (b q̇ + τ)/√(2b)`, `b` the joint's wave impedance), at the range's
/// speed `velocity` (rad/s) and torque `torque` (N·m).
fn energy_rate_max(cfg: &SimConfig, velocity: f64, torque: f64) -> f64 {
    let b = crate::assemble::coupling(cfg).wave_impedance;
    b.iter()
        .map(|&b| {
            let wave = if b > 0.0 {
                (b * velocity + torque).powi(2) / (4.0 * b)
            } else {
                0.0
            };
            (torque * velocity).max(wave)
        })
        .sum()
}

/// The ranges of the 6-DOF system's states: the slave station's own
/// (joint limits plus margin, the handle's speeds), and its bounds on the
/// wrench and `τ̂_e`.
fn cartesian_limits(cfg: &SimConfig) -> teleop_protocol::validity::CartesianLimits {
    let s = crate::cartesian::station::SlaveLimits::crs_a465(cfg.cartesian.max_following_error_m);
    let torque = teleop_sim::crs_a465::CrsA465Params::default().torque_limit;
    teleop_protocol::validity::CartesianLimits {
        joint_min: s.position.0.into(),
        joint_max: s.position.1.into(),
        master_joint_max: 4.0 * std::f64::consts::PI,
        position_max: s.pose_max,
        linear_speed_max: s.linear_speed_max,
        angular_speed_max: s.angular_speed_max,
        wrench_max: crate::cartesian::setup::WRENCH_MAX,
        reaction_torque_max: 2.0 * torque.max(),
    }
}

/// What both sides must share, from the configuration (compared in the
/// handshake). The system is the one of this side's own key: the leader's
/// `device`, the follower's `robot`.
pub fn session_parameters(
    cfg: &SimConfig,
    role: Role,
) -> teleop_protocol::params::SessionParameters {
    let l = &cfg.leader;
    let system = match role {
        Role::Leader => crate::config::System::of_device(cfg.device),
        Role::Follower => crate::config::System::of_robot(cfg.robot),
    };
    let k = crate::assemble::coupling(cfg);
    teleop_protocol::params::SessionParameters {
        period_us: (cfg.period() * 1e6).round() as u32,
        joints: system.joints(),
        watchdog_ms: cfg.watchdog_ms().round() as u32,
        force_gain: l.force_gain,
        target_inertia: l.target_inertia,
        target_damping: l.target_damping,
        target_stiffness: l.target_stiffness,
        scheme: cfg.scheme.code(),
        coupling_kp: k.kp.into(),
        coupling_kd: k.kd.into(),
        wave_impedance: k.wave_impedance.into(),
        transport: cfg.link.transport.code(),
        system: system.code(),
    }
}
