//! The channels of a recording, their JSON schemas, and the JSON each
//! message carries (RECORDING.md is the reference; a test checks that every
//! channel listed here is described there).
//!
//! JSON is written by hand into a reused buffer: a tick's seven messages
//! cost a few microseconds on the writer thread and no allocation once the
//! buffer has grown. Non-finite numbers are written as `null`.

use super::TickRecord;
use crate::bridge::{LogEvent, Truth};
use serde_json::{json, Value};
use std::io::Write;
use teleop_protocol::safety::{Change, Side};

/// A per-side channel: topic `/{side}/{name}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel {
    /// Topic suffix.
    pub name: &'static str,
    /// Written every tick (else on events, or once).
    pub per_tick: bool,
    /// Only where the backend is simulated.
    pub simulated_only: bool,
}

const fn ch(name: &'static str, per_tick: bool, simulated_only: bool) -> Channel {
    Channel {
        name,
        per_tick,
        simulated_only,
    }
}

/// Every channel of one side, in the order RECORDING.md lists them.
pub const CHANNELS: [Channel; 11] = [
    ch("session", false, false),
    ch("joints", true, false),
    ch("perturbation", true, false),
    ch("torque", true, false),
    ch("safety", true, false),
    ch("timing", true, false),
    ch("link", false, false),
    ch("link_stats", false, false),
    ch("truth", true, true),
    ch("gains", true, false),
    ch("events", false, false),
];

/// `leader` or `follower`.
pub fn side_name(side: Side) -> &'static str {
    match side {
        Side::Leader => "leader",
        Side::Follower => "follower",
    }
}

fn vec3(description: &str) -> Value {
    json!({"type": "array", "items": {"type": ["number", "null"]}, "minItems": 3, "maxItems": 3, "description": description})
}

fn num(description: &str) -> Value {
    json!({"type": ["number", "null"], "description": description})
}

fn boolean(description: &str) -> Value {
    json!({"type": "boolean", "description": description})
}

fn text(description: &str) -> Value {
    json!({"type": ["string", "null"], "description": description})
}

/// The JSON schema of channel `name` on `side`.
pub fn schema(side: Side, name: &str) -> Value {
    let (estimate, estimate_doc) = match side {
        Side::Leader => ("tau_h_hat", "estimated operator torque τ̂_h (N·m)"),
        Side::Follower => ("tau_e_hat", "estimated reaction torque τ̂_e (N·m)"),
    };
    let properties = match name {
        "session" => json!({
            "side": text("leader or follower"),
            "scenario": text("scenario the operator plays"),
            "script_start_s": num("script time at the start of teleoperation (s)"),
            "script_rate": num("script time per second of run time"),
            "period_s": num("control period (s)"),
            "clock": text("real (daemons) or simulated (teleop sim)"),
            "epoch_unix_ns": num("log_time of control-clock time 0 (ns since the Unix epoch)"),
            "miss_threshold_us": num("lateness that counts as a deadline miss (µs)"),
            "config_toml": text("the exact configuration of the run, as TOML"),
            "version": text("teleop version"),
        }),
        "joints" => json!({
            "time_us": num("control-clock time (µs)"),
            "position": vec3("encoder positions (rad)"),
            "velocity": vec3("SPO velocity estimate x̂2 (rad/s)"),
            "error": vec3("this side's positions minus the partner's latest (rad)"),
        }),
        "perturbation" => json!({
            "psi_hat": vec3("SPO perturbation estimate ψ̂, eq 18 of 000 (rad/s²)"),
            "torque": vec3("J ψ̂ with the nominal inertia (N·m)"),
            "normalised": vec3("eq 50 (leader, [0,1]) or eq 51 (follower, [-1,0]) of 000 over the recording so far"),
        }),
        "torque" => json!({
            "command": vec3("torque commanded to the actuators (N·m)"),
            estimate: vec3(estimate_doc),
        }),
        "safety" => json!({
            "link": boolean("link green"),
            "amplifiers": boolean("amplifiers powered by the operator's procedure"),
            "holding": boolean("a controlled stop holds the pose"),
            "read": boolean("Read pressed on this side"),
            "teleoperating": boolean("teleoperation running"),
            "fault": text("latched fault (cause), null if none"),
        }),
        "timing" => json!({
            "tick": num("the control loop's tick number (0 at start, no gaps)"),
            "lateness_us": num("how late the tick started after its deadline (µs)"),
            "period_us": num("time since the previous tick started (µs)"),
            "misses": num("deadline misses so far"),
            "skipped": num("ticks skipped after stalls so far"),
            "dropped_records": num("recording records dropped so far (writer ring full)"),
        }),
        "link" => json!({
            "rtt_us": num("round trip from the partner's echo of our timestamp, at the control thread (µs)"),
        }),
        "link_stats" => json!({
            "sent": num("frames sent"),
            "received": num("frames received"),
            "rejected": num("frames rejected"),
            "invalid": num("states out of range"),
            "sessions": num("sessions established"),
        }),
        "truth" => json!({
            "teleoperating": boolean("teleoperation running"),
            "script_time_s": num("where the operator's script stands (s; leader only)"),
            "position": vec3("true joint angles (rad)"),
            "perturbation_torque": vec3("J ψ̂ (N·m)"),
            "tau_e": vec3("true contact torque (N·m; follower)"),
            "tau_e_hat": vec3("estimated reaction torque (N·m; follower)"),
            "tau_h": vec3("hand torque on the leader (N·m; leader)"),
        }),
        "gains" => json!({
            "force_gain": vec3("force-reflection gain k_f in use"),
            "target_inertia": vec3("target inertia J_d in use (kg·m²)"),
            "target_damping": vec3("target damping B_d in use (N·m·s/rad)"),
            "target_stiffness": vec3("target stiffness K in use (N·m/rad)"),
            "progress": num("progress of the last change's ramp, 0 ..= 1 (1 without one)"),
        }),
        "events" => json!({
            "event": text("link, amplifiers, teleoperation, alignment, command, fault, controlled-stop, gains"),
            "text": text("what happened, in words"),
            "cause": text("the fault or refusal, if any"),
        }),
        _ => json!({}),
    };
    json!({
        "title": format!("teleop.{}.{}", side_name(side), name),
        "type": "object",
        "properties": properties,
    })
}

fn write_num(b: &mut Vec<u8>, v: f64) {
    if v.is_finite() {
        let _infallible = write!(b, "{v}");
    } else {
        b.extend_from_slice(b"null");
    }
}

fn field(b: &mut Vec<u8>, first: bool, key: &str) {
    b.extend_from_slice(if first { b"{\"" } else { b",\"" });
    b.extend_from_slice(key.as_bytes());
    b.extend_from_slice(b"\":");
}

fn num_field(b: &mut Vec<u8>, first: bool, key: &str, v: f64) {
    field(b, first, key);
    write_num(b, v);
}

fn vec_field(b: &mut Vec<u8>, first: bool, key: &str, v: &[f64; 3]) {
    field(b, first, key);
    b.push(b'[');
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            b.push(b',');
        }
        write_num(b, *x);
    }
    b.push(b']');
}

fn bool_field(b: &mut Vec<u8>, first: bool, key: &str, v: bool) {
    field(b, first, key);
    b.extend_from_slice(if v { b"true" } else { b"false" });
}

fn str_field(b: &mut Vec<u8>, first: bool, key: &str, v: Option<&str>) {
    field(b, first, key);
    match v {
        Some(s) => {
            let _infallible = serde_json::to_writer(&mut *b, s);
        }
        None => b.extend_from_slice(b"null"),
    }
}

/// Running bounds for the causal eqs 50-51.
#[derive(Debug, Clone, Copy)]
pub(super) struct Bounds([(f64, f64); 3]);

impl Default for Bounds {
    fn default() -> Self {
        Self([(f64::INFINITY, f64::NEG_INFINITY); 3])
    }
}

impl Bounds {
    /// Eq 50 (leader) or 51 (follower) of 000 with the minimum and maximum
    /// over the recording so far (the batch form needs the whole series;
    /// `teleop report --plot` draws that one).
    fn normalise(&mut self, side: Side, a: &[f64; 3]) -> [f64; 3] {
        let mut out = [0.0; 3];
        for ((lo, hi), (x, o)) in self.0.iter_mut().zip(a.iter().zip(&mut out)) {
            if x.is_finite() {
                *lo = lo.min(*x);
                *hi = hi.max(*x);
            }
            let span = *hi - *lo;
            *o = if span > 0.0 {
                match side {
                    Side::Leader => (x - *lo) / span,
                    Side::Follower => (x - *hi) / span,
                }
            } else {
                0.0
            };
        }
        out
    }
}

/// The JSON of tick channel `name` (one of the `per_tick` [`CHANNELS`],
/// plus `link` when the tick measured a round trip); `false` if this tick
/// has nothing for it.
pub(super) fn tick_json(
    b: &mut Vec<u8>,
    side: Side,
    name: &str,
    r: &TickRecord,
    bounds: &mut Bounds,
) -> bool {
    b.clear();
    let j = &r.joints;
    match name {
        "joints" => {
            num_field(b, true, "time_us", r.time_us as f64);
            vec_field(b, false, "position", &j.positions);
            vec_field(b, false, "velocity", &j.velocities);
            vec_field(b, false, "error", &j.following_error);
        }
        "perturbation" => {
            vec_field(b, true, "psi_hat", &j.perturbation);
            vec_field(b, false, "torque", &j.perturbation_torque);
            let n = bounds.normalise(side, &j.perturbation_torque);
            vec_field(b, false, "normalised", &n);
        }
        "torque" => {
            vec_field(b, true, "command", &j.command);
            let key = match side {
                Side::Leader => "tau_h_hat",
                Side::Follower => "tau_e_hat",
            };
            vec_field(b, false, key, &j.estimated_torque);
        }
        "safety" => {
            bool_field(b, true, "link", r.link);
            bool_field(b, false, "amplifiers", r.amplifiers);
            bool_field(b, false, "holding", r.holding);
            bool_field(b, false, "read", r.read);
            bool_field(b, false, "teleoperating", r.teleoperating);
            field(b, false, "fault");
            match r.fault {
                Some(f) => {
                    let _infallible = serde_json::to_writer(&mut *b, &f.to_string());
                }
                None => b.extend_from_slice(b"null"),
            }
        }
        "timing" => {
            num_field(b, true, "tick", r.tick as f64);
            num_field(b, false, "lateness_us", r.lateness_us);
            num_field(b, false, "period_us", r.period_us);
            num_field(b, false, "misses", r.misses as f64);
            num_field(b, false, "skipped", r.skipped as f64);
            num_field(b, false, "dropped_records", r.dropped as f64);
        }
        "link" => match r.rtt_us {
            Some(rtt) => num_field(b, true, "rtt_us", rtt),
            None => return false,
        },
        "truth" => match &r.truth {
            Some(t) => truth_json(b, t),
            None => return false,
        },
        "gains" => match &r.gains {
            Some((g, progress)) => {
                vec_field(b, true, "force_gain", &g.force_gain);
                vec_field(b, false, "target_inertia", &g.target_inertia);
                vec_field(b, false, "target_damping", &g.target_damping);
                vec_field(b, false, "target_stiffness", &g.target_stiffness);
                num_field(b, false, "progress", *progress);
            }
            None => return false,
        },
        _ => return false,
    }
    b.push(b'}');
    true
}

fn truth_json(b: &mut Vec<u8>, t: &Truth) {
    bool_field(b, true, "teleoperating", t.teleoperating);
    num_field(b, false, "script_time_s", t.script_time_s);
    vec_field(b, false, "position", &t.positions);
    vec_field(b, false, "perturbation_torque", &t.perturbation_torque);
    vec_field(b, false, "tau_e", &t.tau_e);
    vec_field(b, false, "tau_e_hat", &t.tau_e_hat);
    vec_field(b, false, "tau_h", &t.tau_h);
}

/// An event's kind, its description, and its cause.
pub fn event_json(e: &LogEvent) -> (&'static str, String, Option<String>) {
    match e {
        LogEvent::Safety(Change::Link(up)) => (
            "link",
            if *up { "link up" } else { "link down" }.into(),
            None,
        ),
        LogEvent::Safety(Change::Amplifiers(on, cause)) => (
            "amplifiers",
            if *on {
                "amplifiers on"
            } else {
                "amplifiers off"
            }
            .into(),
            cause.map(|c| c.to_string()),
        ),
        LogEvent::Safety(Change::Teleoperation(on)) => (
            "teleoperation",
            if *on {
                "teleoperation started"
            } else {
                "teleoperation stopped"
            }
            .into(),
            None,
        ),
        LogEvent::Safety(Change::Alignment(on)) => (
            "alignment",
            if *on {
                "alignment started"
            } else {
                "alignment ended"
            }
            .into(),
            None,
        ),
        LogEvent::Station(f) => (
            "fault",
            "station went to its safe state".into(),
            Some(f.to_string()),
        ),
        LogEvent::Refused(c, r) => ("command", format!("{c:?} refused"), Some(r.to_string())),
        LogEvent::Accepted(c) => ("command", format!("{c:?} accepted"), None),
        LogEvent::Panic => (
            "fault",
            "control tick panicked".into(),
            Some("control thread panicked".into()),
        ),
        LogEvent::Overrun { streak } => (
            "fault",
            format!("{streak} consecutive deadline misses"),
            Some("deadline overrun".into()),
        ),
        LogEvent::Stall { ms } => (
            "fault",
            format!("tick started {ms} ms late"),
            Some("stall".into()),
        ),
        LogEvent::Hardware(h) => ("fault", "hardware fault".into(), Some(h.to_string())),
        LogEvent::Gains(g) => (
            "gains",
            g.to_string(),
            match g {
                crate::bridge::GainEvent::Refused(why) => Some(why.to_string()),
                crate::bridge::GainEvent::NotAgreed { .. } => {
                    Some(teleop_protocol::safety::Fault::GainsNotAgreed.to_string())
                }
                _ => None,
            },
        ),
        LogEvent::ControlledStopDone => (
            "controlled-stop",
            "controlled stop done: pose held, amplifiers off".into(),
            None,
        ),
    }
}

/// The JSON of an event message.
pub(super) fn write_event(b: &mut Vec<u8>, e: &LogEvent) {
    b.clear();
    let (kind, text, cause) = event_json(e);
    str_field(b, true, "event", Some(kind));
    str_field(b, false, "text", Some(&text));
    str_field(b, false, "cause", cause.as_deref());
    b.push(b'}');
}
