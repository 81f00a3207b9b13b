//! Reading an MCAP recording back (channels of RECORDING.md), including one
//! whose writer was killed: the reader scans chunk by chunk and keeps
//! everything up to the first record it cannot parse.

use anyhow::{bail, Context, Result};
use mcap::sans_io::LinearReaderOptions;
use serde::Deserialize;
use std::io::BufReader;
use std::path::Path;
use teleop_runtime::bridge::Truth;

/// What a side's `/{side}/session` message says.
#[derive(Debug, Clone, Deserialize)]
pub struct Session {
    /// `leader` or `follower`.
    pub side: String,
    /// Scenario the operator plays.
    pub scenario: String,
    /// Script time at the start of teleoperation (s).
    pub script_start_s: f64,
    /// Script time per second of run time.
    pub script_rate: f64,
    /// Control period (s).
    pub period_s: f64,
    /// `real` or `simulated`.
    pub clock: String,
    /// Lateness that counts as a deadline miss (µs).
    pub miss_threshold_us: f64,
    /// The exact configuration, as TOML.
    pub config_toml: String,
}

#[derive(Deserialize)]
struct TruthRow {
    teleoperating: bool,
    script_time_s: Option<f64>,
    position: [Option<f64>; 3],
    perturbation_torque: [Option<f64>; 3],
    tau_e: [Option<f64>; 3],
    tau_e_hat: [Option<f64>; 3],
    tau_h: [Option<f64>; 3],
}

fn v(a: [Option<f64>; 3]) -> [f64; 3] {
    a.map(|x| x.unwrap_or(f64::NAN))
}

/// One tick's timing (µs).
#[derive(Debug, Clone, Copy, Deserialize)]
pub struct Timing {
    /// Lateness after the deadline.
    pub lateness_us: Option<f64>,
    /// Time since the previous tick.
    pub period_us: Option<f64>,
    /// Deadline misses so far.
    pub misses: u64,
    /// Ticks skipped so far.
    pub skipped: u64,
    /// Records dropped so far.
    pub dropped_records: u64,
}

/// The link's frame counters.
#[derive(Debug, Clone, Copy, Default, Deserialize)]
pub struct LinkCounters {
    /// Frames sent.
    pub sent: u64,
    /// Frames received.
    pub received: u64,
    /// Frames rejected.
    pub rejected: u64,
    /// States out of range.
    pub invalid: u64,
    /// Sessions established.
    pub sessions: u64,
}

/// An event message.
#[derive(Debug, Clone, Deserialize)]
pub struct Event {
    /// Kind.
    pub event: String,
    /// In words.
    pub text: String,
    /// Fault or refusal.
    pub cause: Option<String>,
}

#[derive(Deserialize)]
struct Rtt {
    rtt_us: Option<f64>,
}

/// One side of a recording; times are `log_time` (ns since the Unix epoch).
#[derive(Debug, Clone)]
pub struct Side {
    /// The session message.
    pub session: Session,
    /// Ground truth per tick (simulated backends).
    pub truth: Vec<(u64, Truth)>,
    /// Timing per tick.
    pub timing: Vec<(u64, Timing)>,
    /// Round-trip samples (µs).
    pub rtt: Vec<(u64, f64)>,
    /// The last link counters.
    pub link: Option<(u64, LinkCounters)>,
    /// Events.
    pub events: Vec<(u64, Event)>,
}

/// A whole recording.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The file.
    pub file: String,
    /// Its sides in the order of their session messages.
    pub sides: Vec<Side>,
    /// Why reading stopped before the end of a finished file (a truncated
    /// recording, e.g. of a killed daemon).
    pub truncated: Option<String>,
}

impl Recording {
    /// The side called `name`.
    pub fn side(&self, name: &str) -> Option<&Side> {
        self.sides.iter().find(|s| s.session.side == name)
    }
}

/// Read `path`.
///
/// # Errors
/// If the file cannot be opened, is not MCAP, or holds no teleop session.
pub fn read(path: &Path) -> Result<Recording> {
    let file = path.display().to_string();
    let f = std::fs::File::open(path).with_context(|| format!("opening {file}"))?;
    let reader = mcap::io::MessageReader::new_with_options(
        BufReader::new(f),
        LinearReaderOptions::default().with_skip_end_magic(true),
    );
    let mut sides: Vec<Side> = Vec::new();
    let mut truncated = None;
    for m in reader {
        let m = match m {
            Ok(m) => m,
            Err(e) if sides.is_empty() => bail!("{file}: not a teleop MCAP recording: {e}"),
            Err(e) => {
                truncated = Some(e.to_string());
                break;
            }
        };
        let topic = &m.channel.topic;
        let Some((side, name)) = topic.trim_start_matches('/').split_once('/') else {
            continue;
        };
        let at = m.log_time;
        let parse = |what: &str| format!("{file}: message on {topic} at {at} ns ({what})");
        if name == "session" {
            let session: Session =
                serde_json::from_slice(&m.data).with_context(|| parse("session"))?;
            sides.push(Side {
                session,
                truth: Vec::new(),
                timing: Vec::new(),
                rtt: Vec::new(),
                link: None,
                events: Vec::new(),
            });
            continue;
        }
        let Some(s) = sides.iter_mut().find(|s| s.session.side == side) else {
            continue;
        };
        match name {
            "truth" => {
                let r: TruthRow = serde_json::from_slice(&m.data).with_context(|| parse(name))?;
                s.truth.push((
                    at,
                    Truth {
                        time_us: 0,
                        teleoperating: r.teleoperating,
                        script_time_s: r.script_time_s.unwrap_or(f64::NAN),
                        positions: v(r.position),
                        perturbation_torque: v(r.perturbation_torque),
                        tau_e_hat: v(r.tau_e_hat),
                        tau_e: v(r.tau_e),
                        tau_h: v(r.tau_h),
                    },
                ));
            }
            "timing" => s.timing.push((
                at,
                serde_json::from_slice(&m.data).with_context(|| parse(name))?,
            )),
            "link" => {
                let r: Rtt = serde_json::from_slice(&m.data).with_context(|| parse(name))?;
                if let Some(rtt) = r.rtt_us {
                    s.rtt.push((at, rtt));
                }
            }
            "link_stats" => {
                s.link = Some((
                    at,
                    serde_json::from_slice(&m.data).with_context(|| parse(name))?,
                ));
            }
            "events" => s.events.push((
                at,
                serde_json::from_slice(&m.data).with_context(|| parse(name))?,
            )),
            _ => {}
        }
    }
    if sides.is_empty() {
        bail!("{file}: no teleop session in this MCAP file (no /leader/session or /follower/session message)");
    }
    Ok(Recording {
        file,
        sides,
        truncated,
    })
}
