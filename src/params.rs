//! `teleop params`: what a side of a configuration sends in its handshake
//! and checks every state against (`PROTOCOL.md` §3.5, §2.2, §5), so that
//! a peer written from the document alone can match the values exactly.
//! The floats print in their shortest exact form: the handshake compares
//! them bit for bit.

use anyhow::Result;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::PathBuf;
use teleop_protocol::message::Role;
use teleop_protocol::params::{SessionParameters, SCHEMES, SYSTEMS, TRANSPORTS};
use teleop_protocol::validity::Limits;
use teleop_runtime::config::SimConfig;
use teleop_runtime::daemon::{session_parameters, state_limits};

/// The side whose parameters are printed.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum RoleArg {
    /// The leader (its `device` gives `system`).
    Leader,
    /// The follower (its `robot` gives `system`).
    Follower,
}

/// `teleop params` options.
#[derive(clap::Args)]
pub struct ParamsArgs {
    /// The side's configuration file (default: the built-in defaults, as a daemon without --config).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Which side's parameters: the leader derives `system` from its `device`, the follower from its `robot`.
    #[arg(long, value_enum)]
    pub role: RoleArg,
    /// Print as JSON.
    #[arg(long)]
    pub json: bool,
}

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn name<'a>(names: &[&'a str], code: u8) -> &'a str {
    names.get(usize::from(code)).copied().unwrap_or("?")
}

/// The parameters in the order the handshake compares them (§3.5): the
/// configuration key, the field, its value.
fn rows(p: &SessionParameters) -> Vec<(&'static str, &'static str, Value)> {
    let system = SYSTEMS
        .get(usize::from(p.system))
        .map_or_else(|| "?".to_string(), |(r, d)| format!("{r} with {d}"));
    vec![
        ("run.period_ms", "period_us", json!(p.period_us)),
        (
            "robot / device",
            "system",
            json!({"code": p.system, "name": system}),
        ),
        ("joints", "joints", json!(p.joints)),
        ("link.watchdog_ms", "watchdog_ms", json!(p.watchdog_ms)),
        ("leader.force_gain", "force_gain", json!(p.force_gain)),
        (
            "leader.target_inertia",
            "target_inertia",
            json!(p.target_inertia),
        ),
        (
            "leader.target_damping",
            "target_damping",
            json!(p.target_damping),
        ),
        (
            "leader.target_stiffness",
            "target_stiffness",
            json!(p.target_stiffness),
        ),
        (
            "scheme",
            "scheme",
            json!({"code": p.scheme, "name": name(&SCHEMES, p.scheme)}),
        ),
        ("schemes.kp", "coupling_kp", json!(p.coupling_kp)),
        ("schemes.kd", "coupling_kd", json!(p.coupling_kd)),
        (
            "schemes.wave.impedance",
            "wave_impedance",
            json!(p.wave_impedance),
        ),
        (
            "link.transport",
            "transport",
            json!({"code": p.transport, "name": name(&TRANSPORTS, p.transport)}),
        ),
    ]
}

fn limits_json(l: &Limits) -> Value {
    let c = &l.cartesian;
    json!({
        "system_0": {
            "positions_rad": {"min": l.position_min, "max": l.position_max},
            "velocity_max_rad_s": l.velocity_max,
            "operator_torque_max_nm": l.operator_torque_max,
            "reaction_torque_max_nm": l.reaction_torque_max,
            "perturbation_max_rad_s2": l.perturbation_max,
            "energy_rate_max_w": l.energy_rate_max,
        },
        "system_1": {
            "follower_joints_rad": {"min": c.joint_min, "max": c.joint_max},
            "master_joint_max_rad": c.master_joint_max,
            "position_max_m": c.position_max,
            "linear_speed_max_m_s": c.linear_speed_max,
            "angular_speed_max_rad_s": c.angular_speed_max,
            "wrench_max": c.wrench_max,
            "reaction_torque_max_nm": c.reaction_torque_max,
        },
    })
}

/// Exact text of a JSON value: floats in their shortest round-trip form;
/// a code with its name as `code (name)`.
fn exact(v: &Value) -> String {
    match (v.get("code"), v.get("name").and_then(Value::as_str)) {
        (Some(code), Some(name)) => format!("{code} ({name})"),
        _ => v.to_string(),
    }
}

/// The report of `teleop params`, as text or JSON.
///
/// # Errors
/// A configuration that does not load.
pub fn run(args: &ParamsArgs) -> Result<String> {
    let (cfg, file) = match &args.config {
        Some(p) => (SimConfig::load(p)?, p.display().to_string()),
        None => (SimConfig::default(), "the built-in defaults".to_string()),
    };
    let (role, side) = match args.role {
        RoleArg::Leader => (Role::Leader, "leader"),
        RoleArg::Follower => (Role::Follower, "follower"),
    };
    let p = session_parameters(&cfg, role);
    let canonical = p.canonical();
    let digest = hex(&p.digest()).replace(' ', "");
    let limits = limits_json(&state_limits(&cfg));
    let rows = rows(&p);
    if args.json {
        let parameters: serde_json::Map<String, Value> = rows
            .iter()
            .map(|(_, field, v)| ((*field).to_string(), v.clone()))
            .collect();
        let out = json!({
            "role": side,
            "config": file,
            "parameters": parameters,
            "canonical_encoding": hex(&canonical).replace(' ', ""),
            "digest_sha256": digest,
            "state_limits": limits,
        });
        return Ok(serde_json::to_string_pretty(&out)?);
    }
    let mut s = String::new();
    let _ = writeln!(
        s,
        "session parameters the {side} of {file} sends (PROTOCOL.md §3.5), in the order they are compared"
    );
    for (key, field, v) in &rows {
        let _ = writeln!(s, "  {key:<24} {field:<17} {}", exact(v));
    }
    let _ = writeln!(
        s,
        "canonical encoding ({} bytes): {}",
        canonical.len(),
        hex(&canonical)
    );
    let _ = writeln!(s, "digest (SHA-256): {digest}");
    let _ = writeln!(
        s,
        "state ranges this side checks before sending and after receiving (PROTOCOL.md §5, §2.2; SI; each side uses its own configuration's, not compared in the handshake):"
    );
    if let Some(m) = limits.as_object() {
        for (system, ranges) in m {
            let _ = writeln!(s, "  {system}: {}", exact(ranges));
        }
    }
    Ok(s)
}
