//! The bare-thread reference `teleop bench` compares the daemons with: a
//! loop on the same absolute deadlines and a TCP echo, under the same
//! real-time set-up, in the same run.

use super::{ReferenceTiming, ECHO_BYTES};
use anyhow::{Context, Result};
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use teleop_runtime::config::SimConfig;
use teleop_runtime::realtime::{self, Applied};
use teleop_runtime::stats::Histogram;

fn monotonic_ns() -> Result<i64> {
    teleop_runtime::clock::monotonic_ns().context("clock_gettime(CLOCK_MONOTONIC)")
}

fn sleep_until(ns: i64) -> Result<()> {
    teleop_runtime::clock::sleep_until_ns(ns).context("clock_nanosleep")
}

/// Run `work` every `period_ns` on absolute deadlines until `end_ns`,
/// recording lateness and period; after a stall longer than a period the
/// deadlines resynchronise, as the daemons' loop does.
fn paced(
    period_ns: i64,
    end_ns: i64,
    lateness: &mut Histogram,
    period: &mut Histogram,
    mut work: impl FnMut() -> Result<()>,
) -> Result<()> {
    let mut deadline = monotonic_ns()? + period_ns;
    let mut last: Option<i64> = None;
    loop {
        sleep_until(deadline)?;
        let start = monotonic_ns()?;
        let late = (start - deadline).max(0);
        lateness.record(late as f64 * 1e-3);
        if let Some(prev) = last {
            period.record((start - prev) as f64 * 1e-3);
        }
        last = Some(start);
        if late > period_ns {
            deadline = start;
        }
        deadline += period_ns;
        if start >= end_ns {
            return Ok(());
        }
        work()?;
    }
}

/// The reference's measurements and the set-up of its threads.
pub(super) struct Reference {
    pub(super) timing: ReferenceTiming,
    pub(super) applied: Vec<Applied>,
}

pub(super) fn reference(cfg: &SimConfig, seconds: f64) -> Result<Reference> {
    let period_ns = (cfg.period() * 1e9).round() as i64;
    let end_ns = monotonic_ns()? + (seconds * 1e9) as i64;
    let listener = TcpListener::bind("127.0.0.1:0").context("reference echo: bind")?;
    // Connected before either thread starts, so a failure cannot leave the server waiting.
    let client = TcpStream::connect(listener.local_addr()?).context("reference echo: connect")?;
    let (control, network) = (cfg.realtime.clone(), cfg.realtime.for_network());

    let net = network.clone();
    let server = std::thread::Builder::new()
        .name("ref-echo-server".into())
        .spawn(move || -> Result<Applied> {
            let applied = realtime::apply(&net, "ref-echo-server")?;
            let (mut s, _) = listener.accept()?;
            s.set_nodelay(true)?;
            let mut buf = [0u8; ECHO_BYTES];
            // Until the client closes.
            while s.read_exact(&mut buf).is_ok() {
                s.write_all(&buf)?;
            }
            Ok(applied)
        })?;
    let echo = std::thread::Builder::new()
        .name("ref-echo-client".into())
        .spawn(move || -> Result<(Histogram, Applied)> {
            let applied = realtime::apply(&network, "ref-echo-client")?;
            let mut s = client;
            s.set_nodelay(true)?;
            let (mut rtt, mut late, mut per) = (
                Histogram::default(),
                Histogram::default(),
                Histogram::default(),
            );
            let mut buf = [0u8; ECHO_BYTES];
            paced(period_ns, end_ns, &mut late, &mut per, || {
                let t0 = monotonic_ns()?;
                s.write_all(&buf).context("reference echo: send")?;
                s.read_exact(&mut buf).context("reference echo: receive")?;
                rtt.record((monotonic_ns()? - t0) as f64 * 1e-3);
                Ok(())
            })?;
            Ok((rtt, applied))
        })?;
    let looped = std::thread::Builder::new().name("ref-loop".into()).spawn(
        move || -> Result<(Histogram, Histogram, Applied)> {
            let applied = realtime::apply(&control, "ref-loop")?;
            let (mut late, mut per) = (Histogram::default(), Histogram::default());
            paced(period_ns, end_ns, &mut late, &mut per, || Ok(()))?;
            Ok((late, per, applied))
        },
    )?;
    let joined = |what: &str| anyhow::anyhow!("reference {what} thread panicked");
    let (late, per, a_loop) = looped.join().map_err(|_| joined("loop"))??;
    let (rtt, a_client) = echo.join().map_err(|_| joined("echo client"))??;
    let a_server = server.join().map_err(|_| joined("echo server"))??;
    Ok(Reference {
        timing: ReferenceTiming {
            lateness_us: late.summary().into(),
            rtt_us: rtt.summary().into(),
            period_us: per.summary().into(),
        },
        applied: vec![a_loop, a_client, a_server],
    })
}
