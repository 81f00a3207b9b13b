//! The leader's pre-authentication path on a thread of its own: accepting
//! connections and running their handshakes, under `SCHED_OTHER`, apart from
//! the `SCHED_FIFO` network workers that carry the session. Whatever an
//! unauthenticated peer makes the leader compute (a replayed Noise message 1
//! costs five X25519 operations) then competes only with ordinary processes,
//! never with the control loop or the live session; and the per-source
//! [`Admission`] bounds how much there is of it. Only an authenticated
//! connection crosses to the session runtime.

use super::admission::{Admission, Limits, Source};
use super::wire::{handshake, user_timeout, Outcome, Steps, Wire, LINGER};
use super::{lock, now_us, SharedLinkStats};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use teleop_protocol::message::Role;
use teleop_protocol::session::{Config, Connection, Event};
use tokio::net::TcpStream;
use tokio::sync::{mpsc, oneshot, watch};
use tracing::{debug, error, info, warn};

/// The handshake thread's name (at most 15 bytes, as Linux keeps it).
pub const THREAD: &str = "teleop-hs";

/// An authenticated connection, handed to the session runtime.
pub(super) struct Authenticated {
    /// The socket, with nothing left unsent.
    pub stream: std::net::TcpStream,
    /// Its connection, authorised (its `Authorised` already sent).
    pub conn: Connection,
}

/// Set the calling thread to `SCHED_OTHER`, nice 0 (a thread inherits
/// `SCHED_FIFO` from the worker that spawned it); returns the policy in
/// effect afterwards.
fn ordinary_scheduling() -> Result<thread_priority::ThreadSchedulePolicy, thread_priority::Error> {
    use thread_priority::{
        set_thread_priority_and_policy, thread_native_id, thread_schedule_policy,
        NormalThreadSchedulePolicy, ThreadPriority, ThreadPriorityOsValue, ThreadSchedulePolicy,
    };
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Os(ThreadPriorityOsValue::default()),
        ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other),
    )?;
    thread_schedule_policy()
}

/// Start the handshake thread: it accepts on `listener` and hands every
/// authenticated connection to `out`, until `stop`. While `live` is set (a
/// session holds the slot), a follower that completes its handshake gets
/// `Close{Busy}` in place of `Authorised`.
///
/// # Errors
/// If the thread or its runtime cannot be started.
#[allow(clippy::too_many_arguments)]
pub(super) fn start(
    listener: std::net::TcpListener,
    cfg: Config,
    limits: Limits,
    stats: SharedLinkStats,
    live: Arc<AtomicBool>,
    epoch: Instant,
    stop: watch::Receiver<bool>,
    out: mpsc::Sender<Authenticated>,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    std::thread::Builder::new()
        .name(THREAD.into())
        .spawn(move || {
            match ordinary_scheduling() {
                Ok(p) => info!(event = "link", thread = THREAD, policy = ?p, "handshakes run apart from the session, under SCHED_OTHER"),
                Err(e) => warn!(event = "link", thread = THREAD, error = ?e, "could not set SCHED_OTHER on the handshake thread; it keeps the policy it inherited"),
            }
            rt.block_on(accept(listener, cfg, limits, (stats, live), epoch, stop, out));
        })
}

/// Counts of what the admission did, logged at most once a second (a flood
/// would otherwise write a line per connection).
#[derive(Default)]
struct Tally {
    evicted: u64,
    rate_limited: u64,
    since: Option<Instant>,
}

impl Tally {
    fn report(&mut self, limits: &Limits) {
        let now = Instant::now();
        let since = *self.since.get_or_insert(now);
        if now.duration_since(since) >= Duration::from_secs(1)
            && self.evicted + self.rate_limited > 0
        {
            warn!(
                event = "link",
                evicted = self.evicted,
                rate_limited = self.rate_limited,
                max_pending = limits.max_pending,
                max_pending_per_source = limits.max_pending_per_source,
                "a flood of unauthenticated connections: {} least-advanced handshakes evicted and {} over their source's rate closed in the last {:.1} s",
                self.evicted,
                self.rate_limited,
                now.duration_since(since).as_secs_f64()
            );
            *self = Tally {
                since: Some(now),
                ..Tally::default()
            };
        }
    }
}

struct Shared {
    table: Mutex<Admission>,
    tally: Mutex<Tally>,
    stats: SharedLinkStats,
    /// A session is live ([`start`]).
    live: Arc<AtomicBool>,
    epoch: Instant,
}

fn guard<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

async fn accept(
    listener: std::net::TcpListener,
    cfg: Config,
    limits: Limits,
    (stats, live): (SharedLinkStats, Arc<AtomicBool>),
    epoch: Instant,
    mut stop: watch::Receiver<bool>,
    out: mpsc::Sender<Authenticated>,
) {
    let listener = match listener
        .set_nonblocking(true)
        .and_then(|()| tokio::net::TcpListener::from_std(listener))
    {
        Ok(l) => l,
        Err(e) => {
            error!(event = "link", error = %e, "listener unusable on the handshake thread: not serving");
            return;
        }
    };
    let shared = Arc::new(Shared {
        table: Mutex::new(Admission::new(limits)),
        tally: Mutex::new(Tally::default()),
        stats,
        live,
        epoch,
    });
    loop {
        let accepted = tokio::select! {
            a = listener.accept() => a,
            _ = stop.changed() => break,
        };
        let (stream, addr) = match accepted {
            Ok(a) => a,
            Err(e) => {
                // Out of file descriptors (EMFILE) and the like: the error
                // repeats at once, so back off (at most 10 log lines a second).
                warn!(event = "link", error = %e, "accept failed; retrying in 100 ms");
                tokio::time::sleep(Duration::from_millis(100)).await;
                continue;
            }
        };
        let source = Source::of(addr.ip());
        let admitted = guard(&shared.table).admit(source);
        if !admitted.evictions.is_empty() {
            lock(&shared.stats).refused_connections += admitted.evictions.len() as u64;
            guard(&shared.tally).evicted += admitted.evictions.len() as u64;
            debug!(event = "link", source = %source, evicted = ?admitted.evictions, "pending handshakes at their limit: the least advanced dropped");
        }
        guard(&shared.tally).report(&limits);
        debug!(event = "link", peer = %addr, "connection; handshake");
        tokio::spawn(one(
            stream,
            addr,
            source,
            admitted.id,
            admitted.evicted,
            cfg.clone(),
            shared.clone(),
            stop.clone(),
            out.clone(),
        ));
        // Let the handshakes already woken run before the next accept: a
        // burst of connections cannot outrun an honest follower's next step.
        tokio::task::yield_now().await;
    }
}

/// The admission's view of one handshake: steps reported, the rate charged
/// before the Noise message is read.
struct Admitted<'a> {
    shared: &'a Shared,
    id: u64,
    source: Source,
    charged: bool,
}

impl Steps for Admitted<'_> {
    fn may_continue(&mut self, conn: &mut Connection) -> bool {
        conn.set_busy(self.shared.live.load(Ordering::Acquire));
        if self.charged || !conn.awaits_noise_message() {
            return true;
        }
        self.charged = true;
        let now = now_us(self.shared.epoch);
        if guard(&self.shared.table).charge(self.source, now) {
            return true;
        }
        lock(&self.shared.stats).refused_connections += 1;
        guard(&self.shared.tally).rate_limited += 1;
        debug!(event = "link", source = %self.source, "over its handshake rate: closed before its Noise message is read");
        false
    }

    fn stepped(&mut self, conn: &Connection) {
        guard(&self.shared.table).progress(self.id, conn.handshake_step());
    }
}

/// Log why a handshake did not authenticate (the leader's log is the only
/// place that says which of the refusals it was).
fn log_refusal(conn: &mut Connection, peer: &str, stats: &SharedLinkStats) {
    while let Some(e) = conn.poll_event() {
        match e {
            Event::Closed {
                code: teleop_protocol::CloseCode::Busy,
                by_peer: false,
            } => {
                lock(stats).refused_connections += 1;
                warn!(event = "link", peer, "authenticated follower refused: a session is live (Close{{Busy}} in place of Authorised)");
            }
            Event::Closed { code, by_peer } => {
                info!(event = "link", peer, code = ?code, by_peer, "handshake refused ({code:?}): {}", super::explain(code, by_peer, Role::Leader))
            }
            Event::ParameterMismatch(m) => {
                error!(event = "link", peer, mismatch = %m, "refused: the two sides are configured differently: {m}")
            }
            Event::Rejected(err) => match super::not_teleop(&err, Role::Leader) {
                Some(m) => warn!(event = "link", peer, error = %err, "{m}"),
                None => warn!(event = "rejected", peer, error = %err, "handshake frame rejected"),
            },
            Event::Refused(r) => {
                // The wire said only `Refused`; this is the one place that says which.
                warn!(event = "link", peer, refusal = %r, "follower refused: {r}")
            }
            _ => {}
        }
    }
}

#[allow(clippy::too_many_arguments)]
async fn one(
    stream: TcpStream,
    addr: SocketAddr,
    source: Source,
    id: u64,
    mut evicted: oneshot::Receiver<()>,
    cfg: Config,
    shared: Arc<Shared>,
    mut stop: watch::Receiver<bool>,
    out: mpsc::Sender<Authenticated>,
) {
    let mut w = Wire::new(stream, user_timeout(cfg.parameters.watchdog_ms));
    let mut conn = Connection::server(cfg, rand::random(), rand::random(), now_us(shared.epoch));
    let mut steps = Admitted {
        shared: &shared,
        id,
        source,
        charged: false,
    };
    let cancel = async {
        tokio::select! {
            _ = &mut evicted => {}
            _ = stop.wait_for(|s| *s) => {}
        }
    };
    match handshake(&mut w, &mut conn, shared.epoch, cancel, &mut steps).await {
        Outcome::Authorised => {
            guard(&shared.table).done(id);
            if let Some(stream) = w.into_std().await {
                // Full only if the session side has stopped: then drop it.
                let _stopping = out.send(Authenticated { stream, conn }).await;
            }
        }
        Outcome::Closed => {
            log_refusal(&mut conn, &addr.to_string(), &shared.stats);
            let _ = w.flush(&mut conn);
            // The lingering socket still counts against the limits, and goes
            // first when room is needed.
            if guard(&shared.table).linger(id) {
                tokio::select! {
                    () = w.linger() => {}
                    _ = &mut evicted => {}
                    () = tokio::time::sleep(LINGER) => {}
                }
            }
            guard(&shared.table).done(id);
        }
        Outcome::Dropped => guard(&shared.table).done(id),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_handshake_thread_runs_sched_other_even_when_spawned_from_a_fifo_thread() {
        use thread_priority::{NormalThreadSchedulePolicy, ThreadSchedulePolicy};
        let cfg = crate::config::RealtimeConfig {
            lock_memory: false,
            ..Default::default()
        };
        let policy = std::thread::spawn(move || {
            // FIFO where permitted (root, CAP_SYS_NICE); otherwise the test
            // still checks the policy that results.
            let fifo = crate::realtime::apply(&cfg, "test-fifo").map(|a| a.priority.is_some());
            std::thread::spawn(ordinary_scheduling)
                .join()
                .map(|p| (fifo, p))
        })
        .join()
        .unwrap()
        .unwrap();
        println!("spawned from a FIFO thread: {:?}", policy.0);
        assert_eq!(
            policy.1.unwrap(),
            ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Other)
        );
    }
}
