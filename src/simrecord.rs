//! `teleop sim --record`: the lockstep run recorded on the channels the
//! daemons write (RECORDING.md), on the simulated clock, through the same
//! writer thread. A full ring makes the simulation wait, never drop: it has
//! no deadline to keep.

use crate::config::SimConfig;
use crate::report::Report;
use crate::scenario::Scenario;
use crate::series::Series;
use crate::sim::{Setup, TickSample};
use anyhow::Result;
use std::path::Path;
use teleop_protocol::safety::Side;
use teleop_runtime::bridge::Joints;
use teleop_runtime::record::{self, Record, Recorder, SessionInfo, Source, TickRecord};

fn tick(k: u64, time_us: u64, joints: Joints, truth: teleop_runtime::bridge::Truth) -> Record {
    Record::Tick(TickRecord {
        time_us,
        tick: k,
        link: true,
        amplifiers: true,
        read: true,
        teleoperating: true,
        joints,
        truth: Some(truth),
        ..TickRecord::default()
    })
}

fn push(ring: &mut rtrb::Producer<Record>, r: Record) {
    let mut r = r;
    loop {
        match ring.push(r) {
            Ok(()) => return,
            Err(rtrb::PushError::Full(back)) => {
                r = back;
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        }
    }
}

/// Run `setup` on `scenario` as [`Setup::run`] does, recording into `path`.
///
/// # Errors
/// If the file cannot be written or a station went to its safe state.
pub fn run(
    setup: Setup,
    cfg: &SimConfig,
    scenario: &Scenario,
    series: bool,
    path: &Path,
) -> Result<(Report, Option<Series>)> {
    let file = Recorder::create(path)?;
    let epoch = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default()
        .as_nanos() as u64;
    let (mut ltx, lrx) = record::ring();
    let (mut ftx, frx) = record::ring();
    let source = |side, records| {
        let mut session = SessionInfo::new(cfg, side, "simulated", epoch);
        session.scenario = scenario.name.into();
        session.script_start_s = 0.0;
        session.script_rate = 1.0;
        Source {
            side,
            records,
            link: None,
            session,
        }
    };
    let recorder = Recorder::start(
        file,
        path,
        vec![source(Side::Leader, lrx), source(Side::Follower, frx)],
    )?;
    let period = setup.period();
    let result = setup.run_with(scenario, series, &mut |t, s: &TickSample| {
        let (l, f) = s.truths(t);
        let k = (t / period).round() as u64;
        push(&mut ltx, tick(k, l.time_us, s.leader_joints, l));
        push(&mut ftx, tick(k, f.time_us, s.follower_joints, f));
    });
    drop((ltx, ftx));
    match (recorder.finish(), result) {
        (Ok(written), result) => {
            eprintln!("recorded {written} ticks to {}", path.display());
            Ok(result?)
        }
        // a recording that could not be finished must not hide a fault
        (Err(e), Err(fault)) => {
            eprintln!(
                "teleop: the recording {} was not finished: {e:#}",
                path.display()
            );
            Err(fault.into())
        }
        (Err(e), Ok(_)) => Err(e.into()),
    }
}
