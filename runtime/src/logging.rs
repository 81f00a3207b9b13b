//! tracing setup and the logger task that turns the control thread's events
//! into one structured log event each.

use crate::bridge::{GainEvent, LogEvent};
use std::time::Duration;
use teleop_protocol::safety::Change;
use tracing::{error, info, warn};

/// Log output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line, with timestamps.
    Json,
}

/// Install the global subscriber (`RUST_LOG` filters; default `info`).
pub fn init(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    use std::io::IsTerminal;
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal());
    let _ = match format {
        LogFormat::Text => builder.try_init(),
        LogFormat::Json => builder.json().flatten_event(true).try_init(),
    };
}

/// Drain the control thread's events until the ring is abandoned.
pub async fn run(side: &'static str, mut events: rtrb::Consumer<LogEvent>) {
    let mut t = tokio::time::interval(Duration::from_millis(5));
    loop {
        t.tick().await;
        while let Ok(e) = events.pop() {
            emit(side, e);
        }
        if events.is_abandoned() && events.is_empty() {
            break;
        }
    }
}

fn emit(side: &'static str, e: LogEvent) {
    match e {
        // The link task logs link changes with peer and close code.
        LogEvent::Safety(Change::Link(_)) => {}
        LogEvent::Safety(Change::Amplifiers(on, cause)) => match cause {
            Some(c) => warn!(side, event = "amplifiers", on, cause = %c, "amplifiers off: {c}"),
            None => info!(
                side,
                event = "amplifiers",
                on,
                "amplifiers {}",
                if on { "on" } else { "off" }
            ),
        },
        LogEvent::Safety(Change::Teleoperation(on)) => {
            info!(
                side,
                event = "teleoperation",
                on,
                "teleoperation {}",
                if on { "started" } else { "stopped" }
            )
        }
        LogEvent::Safety(Change::Alignment(on)) => {
            info!(
                side,
                event = "alignment",
                on,
                "alignment {}",
                if on { "started" } else { "ended" }
            )
        }
        LogEvent::Station(f) => {
            error!(side, event = "fault", cause = %f, "station safe state: {f}")
        }
        LogEvent::Refused(cmd, r) => {
            warn!(side, event = "command", command = ?cmd, refused = %r, "refused: {r}")
        }
        LogEvent::Accepted(cmd) => info!(side, event = "command", command = ?cmd, "accepted"),
        LogEvent::Panic => error!(
            side,
            event = "fault",
            cause = "control thread panicked",
            "control tick panicked; amplifiers off"
        ),
        LogEvent::Overrun { streak } => error!(
            side,
            event = "fault",
            cause = "deadline overrun",
            streak,
            "control deadlines missed"
        ),
        LogEvent::Stall { ms } => error!(
            side,
            event = "fault",
            cause = "stall",
            late_ms = ms,
            "control tick started {ms} ms late"
        ),
        LogEvent::Hardware(h) => {
            error!(side, event = "fault", cause = %h, "hardware: {h}; amplifiers off")
        }
        LogEvent::Gains(g) => match g {
            GainEvent::Refused(_) | GainEvent::Answered { .. } => {
                warn!(side, event = "gains", "{g}")
            }
            GainEvent::NotAgreed { .. } => error!(side, event = "gains", "{g}"),
            _ => info!(side, event = "gains", "{g}"),
        },
        LogEvent::ControlledStopDone => info!(
            side,
            event = "amplifiers",
            on = false,
            "controlled stop done: pose held, amplifiers off"
        ),
    }
}
