//! The writer thread: drains the control threads' rings into an MCAP file.

use super::channels::{schema, tick_json, write_event, Bounds, CHANNELS};
use super::{Record, FLUSH_EVERY};
use crate::link::SharedLinkStats;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use teleop_protocol::safety::Side;

/// A recording that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// The file could not be created or written.
    #[error("recording {file}: {source}")]
    Io {
        /// The MCAP file.
        file: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("recording {file}: {source}")]
    Mcap {
        /// The MCAP file.
        file: String,
        /// Cause.
        source: mcap::McapError,
    },
}

/// What the `/{side}/session` message and the file's metadata say of a side.
#[derive(Debug, Clone, Serialize)]
pub struct SessionInfo {
    /// `leader` or `follower`.
    pub side: &'static str,
    /// Scenario the operator plays.
    pub scenario: String,
    /// Script time at the start of teleoperation (s).
    pub script_start_s: f64,
    /// Script time per second of run time.
    pub script_rate: f64,
    /// Control period (s).
    pub period_s: f64,
    /// `real` (daemons) or `simulated` (`teleop sim`).
    pub clock: &'static str,
    /// `log_time` of control-clock time 0 (ns since the Unix epoch).
    pub epoch_unix_ns: u64,
    /// Lateness that counts as a deadline miss (µs).
    pub miss_threshold_us: f64,
    /// The exact configuration of the run.
    pub config_toml: String,
    /// teleop version.
    pub version: &'static str,
}

impl SessionInfo {
    /// The session of `side` under `cfg`; `clock` is `real` or `simulated`.
    pub fn new(
        cfg: &crate::config::SimConfig,
        side: Side,
        clock: &'static str,
        epoch_unix_ns: u64,
    ) -> Self {
        let scenario = match side {
            Side::Leader => &cfg.leader_daemon.scenario,
            Side::Follower => &cfg.follower_daemon.scenario,
        };
        Self {
            side: super::side_name(side),
            scenario: scenario.clone(),
            script_start_s: cfg.leader_daemon.script_start_s,
            script_rate: cfg.leader_daemon.script_rate,
            period_s: cfg.period(),
            clock,
            epoch_unix_ns,
            miss_threshold_us: cfg.realtime.miss_threshold_ms * 1e3,
            config_toml: toml::to_string(cfg).unwrap_or_default(),
            version: env!("CARGO_PKG_VERSION"),
        }
    }
}

/// A recording ring: the producer goes to the control thread
/// ([`crate::daemon::Hooks`]), the consumer into a [`Source`].
pub fn ring() -> (rtrb::Producer<Record>, rtrb::Consumer<Record>) {
    rtrb::RingBuffer::new(super::RING_CAPACITY)
}

/// One side's ring and what the writer knows of it.
pub struct Source {
    /// Which side.
    pub side: Side,
    /// The control thread's records.
    pub records: rtrb::Consumer<Record>,
    /// The link's frame counters, sampled at every flush (daemons).
    pub link: Option<SharedLinkStats>,
    /// The session message.
    pub session: SessionInfo,
}

/// The writer thread of one MCAP file. It ends, and finishes the file
/// (summary and footer), once every source's ring is abandoned (its control
/// thread has stopped) and drained.
pub struct Recorder {
    path: PathBuf,
    thread: Option<JoinHandle<Result<u64, RecorderError>>>,
    abort: Arc<AtomicBool>,
}

type McapWriter = mcap::Writer<BufWriter<File>>;

struct Lane {
    side: Side,
    records: rtrb::Consumer<Record>,
    link: Option<SharedLinkStats>,
    epoch_ns: u64,
    /// Channel ids in the order of [`CHANNELS`].
    ids: [u16; CHANNELS.len()],
    seq: u32,
    bounds: Bounds,
    last_ns: u64,
}

impl Recorder {
    /// Create `path` before anything runs, so that a bad path fails at once.
    ///
    /// # Errors
    /// If the file cannot be created.
    pub fn create(path: &Path) -> Result<File, RecorderError> {
        File::create(path).map_err(io_err(path))
    }

    /// Write the schemas, channels, metadata and session messages into `f`
    /// (made by [`Recorder::create`] at `path`), and start the writer thread.
    ///
    /// # Errors
    /// If the file cannot be written.
    pub fn start(f: File, path: &Path, sources: Vec<Source>) -> Result<Self, RecorderError> {
        let file = path.display().to_string();
        let mc = |source| RecorderError::Mcap {
            file: file.clone(),
            source,
        };
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .profile("")
            .library(concat!("teleop ", env!("CARGO_PKG_VERSION")))
            .chunk_size(Some(1 << 20))
            .create(BufWriter::new(f))
            .map_err(mc)?;
        let mut lanes = Vec::new();
        for s in sources {
            let mut ids = [0; CHANNELS.len()];
            let side = super::side_name(s.side);
            for (id, c) in ids.iter_mut().zip(CHANNELS) {
                let sc = serde_json::to_vec(&schema(s.side, c.name)).unwrap_or_default();
                let schema_id = w
                    .add_schema(&format!("teleop.{side}.{}", c.name), "jsonschema", &sc)
                    .map_err(mc)?;
                *id = w
                    .add_channel(
                        schema_id,
                        &format!("/{side}/{}", c.name),
                        "json",
                        &BTreeMap::new(),
                    )
                    .map_err(mc)?;
            }
            let meta = serde_json::to_value(&s.session).unwrap_or_default();
            let metadata = meta
                .as_object()
                .map(|m| {
                    m.iter()
                        .map(|(k, v)| (k.clone(), v.as_str().map_or(v.to_string(), String::from)))
                        .collect()
                })
                .unwrap_or_default();
            w.write_metadata(&mcap::records::Metadata {
                name: format!("teleop.{side}"),
                metadata,
            })
            .map_err(mc)?;
            let mut lane = Lane {
                side: s.side,
                records: s.records,
                link: s.link,
                epoch_ns: s.session.epoch_unix_ns,
                ids,
                seq: 0,
                bounds: Bounds::default(),
                last_ns: s.session.epoch_unix_ns,
            };
            let data = serde_json::to_vec(&s.session).unwrap_or_default();
            lane.write(&mut w, 0, lane.epoch_ns, &data).map_err(mc)?;
            lanes.push(lane);
        }
        w.flush().map_err(mc)?;
        let abort = Arc::new(AtomicBool::new(false));
        let stop = abort.clone();
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || run(w, lanes, &stop, &file))
            .map_err(io_err(path))?;
        Ok(Self {
            path: path.to_path_buf(),
            thread: Some(thread),
            abort,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Wait until every control thread has stopped and the file is finished;
    /// returns the records written.
    ///
    /// # Errors
    /// The first write error of the thread.
    pub fn finish(mut self) -> Result<u64, RecorderError> {
        self.join()
    }

    fn join(&mut self) -> Result<u64, RecorderError> {
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(RecorderError::Io {
                file: self.path.display().to_string(),
                source: std::io::Error::other("the recorder thread panicked"),
            }),
            None => Ok(0),
        }
    }
}

impl Drop for Recorder {
    /// A recorder dropped without [`Recorder::finish`] (an error path) stops
    /// at once and finishes the file with what it has.
    fn drop(&mut self) {
        self.abort.store(true, Ordering::SeqCst);
        let _already_reported_or_abandoned = self.join();
    }
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> RecorderError + '_ {
    move |source| RecorderError::Io {
        file: path.display().to_string(),
        source,
    }
}

impl Lane {
    fn write(
        &mut self,
        w: &mut McapWriter,
        channel: usize,
        log_time: u64,
        data: &[u8],
    ) -> mcap::McapResult<()> {
        self.seq = self.seq.wrapping_add(1);
        self.last_ns = log_time;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: self.ids[channel],
                sequence: self.seq,
                log_time,
                publish_time: log_time,
            },
            data,
        )
    }

    /// Write what the ring holds; returns the records taken.
    fn drain(&mut self, w: &mut McapWriter, buf: &mut Vec<u8>) -> mcap::McapResult<u64> {
        let mut n = 0;
        while let Ok(r) = self.records.pop() {
            n += 1;
            match r {
                Record::Tick(t) => {
                    let at = self.epoch_ns + t.time_us * 1000;
                    for (i, c) in CHANNELS.iter().enumerate() {
                        if (c.per_tick || c.name == "link")
                            && tick_json(buf, self.side, c.name, &t, &mut self.bounds)
                        {
                            self.write(w, i, at, buf)?;
                        }
                    }
                }
                Record::Event(us, e) => {
                    write_event(buf, &e);
                    let i = channel_index("events");
                    self.write(w, i, self.epoch_ns + us * 1000, buf)?;
                }
            }
        }
        Ok(n)
    }

    fn link_stats(&mut self, w: &mut McapWriter) -> mcap::McapResult<()> {
        let Some(l) = &self.link else {
            return Ok(());
        };
        let s = l.lock().unwrap_or_else(|p| p.into_inner()).summary();
        let data = serde_json::to_vec(&serde_json::json!({
            "sent": s.sent, "received": s.received, "rejected": s.rejected,
            "invalid": s.invalid, "sessions": s.sessions,
        }))
        .unwrap_or_default();
        let at = self.last_ns;
        self.write(w, channel_index("link_stats"), at, &data)
    }
}

fn channel_index(name: &str) -> usize {
    CHANNELS.iter().position(|c| c.name == name).unwrap_or(0)
}

fn run(
    mut w: McapWriter,
    mut lanes: Vec<Lane>,
    abort: &AtomicBool,
    file: &str,
) -> Result<u64, RecorderError> {
    let mc = |source| RecorderError::Mcap {
        file: file.to_string(),
        source,
    };
    let mut buf = Vec::with_capacity(512);
    let mut total = 0;
    let mut flushed = Instant::now();
    loop {
        let mut taken = 0;
        for l in &mut lanes {
            taken += l.drain(&mut w, &mut buf).map_err(mc)?;
        }
        total += taken;
        let done = lanes
            .iter()
            .all(|l| l.records.is_abandoned() && l.records.is_empty());
        if done || abort.load(Ordering::SeqCst) {
            break;
        }
        if flushed.elapsed() >= FLUSH_EVERY {
            for l in &mut lanes {
                l.link_stats(&mut w).map_err(mc)?;
            }
            // Finishes the chunk and flushes the file: a kill from here on
            // leaves everything so far readable.
            w.flush().map_err(mc)?;
            flushed = Instant::now();
        }
        if taken == 0 {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    for l in &mut lanes {
        l.link_stats(&mut w).map_err(mc)?;
    }
    w.finish().map_err(mc)?;
    Ok(total)
}
