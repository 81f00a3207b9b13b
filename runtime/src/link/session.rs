//! The session loop: moves the control thread's states and signals to the
//! connection and the partner's states and events back, with the watchdog
//! and the round-trip measurement.

use super::datagram::Udp;
use super::wire::Wire;
use super::{lock, now_us, Ended, Net, SharedLinkStats, WireState, RESERVED_SLOTS, TIMER};
use crate::bridge::{Inbound, Outbound, Signals};
use crate::gains::Proposal;
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_protocol::message::Message;
use teleop_protocol::safety::Fault;
use teleop_protocol::session::{Connection, Event, SendError};
use teleop_protocol::CloseCode;
use tokio::io::AsyncReadExt;
use tokio::sync::watch;
use tracing::{error, info, warn};

/// Wait until the control thread has taken the previous session's loss, so
/// that it can never see a new link-up before the old link-down.
pub(super) async fn link_loss_taken(signals: Arc<Signals>) {
    while signals.link_lost_pending() {
        tokio::time::sleep(Duration::from_millis(1)).await;
    }
}

/// What the session loop does next.
enum Wakeup {
    Read(std::io::Result<usize>),
    Datagram(Option<(usize, std::net::SocketAddr)>),
    Control,
    Timer,
    Stop,
}

/// Drive a connection, usually just authorised by [`handshake`], until it
/// ends; reports link up and down to the control thread. A connection that
/// the handshake left closed is reported as lost with its cause. `udp` is
/// the datagram path of a `link.transport = "udp"` session (`PROTOCOL.md`
/// §9): its states travel there, all else on `w`.
pub(super) async fn session<L: WireState, R: WireState>(
    mut w: Wire,
    mut udp: Option<Udp>,
    mut conn: Connection,
    net: &mut Net<L, R>,
    stats: &SharedLinkStats,
    epoch: Instant,
    stop: &mut watch::Receiver<bool>,
) -> Ended {
    let peer = w.peer.clone();
    let role = L::ROLE;
    // Requests left from before this session do not apply to it.
    net.ports.signals.take_close();
    net.ports.signals.take_switch_off();
    net.drain();
    let mut wake_buf = [0u8; 64];
    let mut timer = tokio::time::interval(TIMER);
    timer.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut authorised = false;
    let mut ended: Option<(Ended, Fault)> = None;
    let mut last_counters = conn.counters();
    let mut rtts = PendingRtts::default();
    let mut last_echo = 0u64;
    // When the partner's latest timestamps arrived (theirs, our µs), for the
    // hold time stamped on our echo of them.
    let mut arrivals = [(0u64, 0u64); 8];
    let mut next_arrival = 0usize;
    let mut stopping = false;
    let mut shutdown_sent = false;
    let mut partner_stopped = false;
    let mut refused = Refusals::default();
    let mut first = true;
    while ended.is_none() {
        // The first pass handles what the handshake left queued (Authorised).
        if !first {
            let wakeup = tokio::select! {
                r = w.rd.read(&mut w.buf) => Wakeup::Read(r),
                d = Udp::recv(&mut udp) => Wakeup::Datagram(d),
                _ = net.wake.recv(&mut wake_buf) => Wakeup::Control,
                _ = timer.tick() => Wakeup::Timer,
                _ = stop.changed(), if !stopping => Wakeup::Stop,
            };
            let now = now_us(epoch);
            match wakeup {
                Wakeup::Read(Ok(0) | Err(_)) => {
                    if !conn.is_closed() {
                        warn!(event = "link", peer = %peer, "connection closed or reset by peer");
                    }
                    ended = Some((Ended::Lost, Fault::ConnectionLost));
                }
                Wakeup::Read(Ok(n)) => conn.handle_bytes(&w.buf[..n], now),
                Wakeup::Datagram(Some((n, from))) => {
                    if let Some(u) = udp.as_mut() {
                        u.deliver(&mut conn, n, from, now);
                    }
                }
                Wakeup::Datagram(None) => {}
                Wakeup::Control => while net.wake.try_recv(&mut wake_buf).is_ok() {},
                Wakeup::Timer => conn.handle_timeout(now),
                // The control thread raises the shutdown signal when it stops; wait for it.
                Wakeup::Stop => stopping = true,
            }
        }
        first = false;
        // What the control thread asked for, then its states.
        let signals = &net.ports.signals;
        if let Some(code) = signals.take_close() {
            conn.close(code);
        }
        if signals.take_switch_off() && authorised {
            send(&mut conn, &Message::SwitchOff);
        }
        if signals.shutdown_requested() && !shutdown_sent {
            shutdown_sent = true;
            stopping = true;
            if authorised {
                send(
                    &mut conn,
                    &Message::Shutdown {
                        reason: CloseCode::Normal,
                    },
                );
            }
            conn.close(CloseCode::Normal);
        }
        while let Ok(out) = net.ports.outbound.pop() {
            if !authorised || conn.is_closed() {
                continue;
            }
            let m = match out {
                Outbound::State(mut s) => {
                    if let Some(&(_, at)) = arrivals.iter().find(|a| a.0 == s.echoed() && a.0 > 0) {
                        let held = now_us(epoch).saturating_sub(at);
                        s.set_echo_delay(held.min(u64::from(u32::MAX)) as u32);
                    }
                    s.into_message()
                }
                Outbound::GainProposal(p) => Message::GainProposal {
                    id: p.id,
                    ramp_ms: p.ramp_ms,
                    from: p.from,
                    to: p.to,
                },
                Outbound::GainAnswer { id, verdict } => Message::GainAnswer { id, verdict },
                Outbound::GainStart { id, start_us } => Message::GainStart { id, start_us },
            };
            if let Some(f) = refused.send(&mut conn, &m) {
                ended.get_or_insert((Ended::Lost, f));
            }
        }
        if let Some(u) = udp.as_mut() {
            u.flush(&mut conn);
        }
        if let Err(f) = w.flush(&mut conn) {
            ended.get_or_insert((Ended::Lost, f));
        }
        while let Some(e) = conn.poll_event() {
            match &e {
                Event::Authorised { peer: id } => {
                    authorised = true;
                    lock(stats).sessions += 1;
                    info!(event = "link", status = "green", peer = %peer, identity = %id, "link up: session authorised");
                    net.event(Inbound::LinkUp);
                }
                Event::PartnerSwitchOff => {
                    info!(event = "partner", "partner switched off");
                    net.event(Inbound::PartnerSwitchOff);
                }
                Event::PartnerShutdown(reason) => {
                    partner_stopped = true;
                    info!(event = "partner", reason = ?reason, "partner shut down");
                    net.event(Inbound::PartnerShutdown);
                }
                Event::GainProposal {
                    id,
                    ramp_ms,
                    from,
                    to,
                } => {
                    info!(
                        event = "gains",
                        id, ramp_ms, "the leader proposes a gain change"
                    );
                    net.event(Inbound::GainProposal(Proposal {
                        id: *id,
                        ramp_ms: *ramp_ms,
                        from: *from,
                        to: *to,
                    }));
                }
                Event::GainAnswer { id, verdict } => {
                    info!(event = "gains", id, verdict = %verdict, "the follower answered a gain change");
                    net.event(Inbound::GainAnswer {
                        id: *id,
                        verdict: *verdict,
                    });
                }
                Event::GainStart { id, start_us } => {
                    let start = Inbound::GainStart {
                        id: *id,
                        start_us: *start_us,
                    };
                    // Lost, the leader would ramp alone: end the session instead.
                    if net.ports.inbound.push(start).is_err() {
                        error!(
                            event = "gains",
                            id,
                            "control ring full: a gain change cannot start on this side; closing"
                        );
                        conn.close(CloseCode::ConfigMismatch);
                    }
                }
                Event::Rejected(err) => match super::not_teleop(err, role) {
                    Some(m) => error!(event = "link", peer = %peer, error = %err, "{m}"),
                    None => warn!(event = "rejected", error = %err, "frame rejected"),
                },
                Event::InvalidData(v) => {
                    warn!(event = "invalid-data", direction = "receive", error = %v, "state not used")
                }
                Event::ParameterMismatch(m) => {
                    error!(event = "link", peer = %peer, mismatch = %m, "refused: the two sides are configured differently: {m}");
                    ended.get_or_insert((Ended::Lost, Fault::ParameterMismatch(*m)));
                }
                Event::Closed { code, by_peer } => {
                    let who = if *by_peer { "peer" } else { "us" };
                    let why = super::explain(*code, *by_peer, role);
                    if *code == CloseCode::Normal {
                        info!(event = "link", status = "red", peer = %peer, code = ?code, by = who, "session closed ({code:?}): {why}");
                    } else {
                        warn!(event = "link", status = "red", peer = %peer, code = ?code, by = who, "session closed ({code:?}): {why}");
                    }
                    let kind = if stopping {
                        Ended::Stopped
                    } else if *code == CloseCode::Busy && *by_peer {
                        Ended::Busy
                    } else {
                        Ended::Lost
                    };
                    ended.get_or_insert((kind, Fault::Closed(*code)));
                }
                _ => {
                    if let Some(r) = R::from_event(&e) {
                        let now = now_us(epoch);
                        arrivals[next_arrival] = (r.time_us(), now);
                        next_arrival = (next_arrival + 1) % arrivals.len();
                        if let Some((echo, held)) = r.echo_us() {
                            if echo != last_echo {
                                last_echo = echo;
                                let rtt = now.saturating_sub(echo).saturating_sub(held);
                                rtts.push(rtt as f64);
                            }
                        }
                        // States never take the slots reserved for control events.
                        if net.ports.inbound.slots() > RESERVED_SLOTS {
                            let _stale_state_dropped = net.ports.inbound.push(Inbound::Remote(r));
                        }
                    }
                }
            }
        }
        // Never wait for the statistics' lock here: its readers (the
        // operator endpoint, the recorder) run at normal priority, and a
        // reader preempted while holding it would stall this real-time task
        // (priority inversion; a demo under load lost its link so). What
        // cannot be published now is published on a later pass.
        if let Some(mut s) = try_lock(stats) {
            let c = conn.counters();
            s.sent += c.sent - last_counters.sent;
            s.received += c.received - last_counters.received;
            s.rejected += c.rejected - last_counters.rejected;
            s.invalid += c.invalid - last_counters.invalid;
            s.duplicates += c.duplicates - last_counters.duplicates;
            s.too_old += c.too_old - last_counters.too_old;
            s.reordered += c.reordered - last_counters.reordered;
            s.skipped = s.skipped.saturating_add(c.skipped - last_counters.skipped);
            last_counters = c;
            rtts.publish(&mut s.rtt);
        }
    }
    rtts.publish(&mut lock(stats).rtt);
    if let Some(u) = &udp {
        lock(stats).unsent += u.unsent();
    }
    let (mut kind, fault) = ended.unwrap_or((Ended::Lost, Fault::ConnectionLost));
    if kind == Ended::Lost && partner_stopped {
        kind = Ended::PartnerStopped;
    }
    net.event(Inbound::LinkDown(fault));
    net.ports.signals.set_link_lost();
    w.finish();
    kind
}

/// The statistics if nobody holds them (a poisoned lock still counts: the
/// counters are plain numbers).
fn try_lock(stats: &SharedLinkStats) -> Option<std::sync::MutexGuard<'_, crate::stats::LinkStats>> {
    match stats.try_lock() {
        Ok(g) => Some(g),
        Err(std::sync::TryLockError::Poisoned(p)) => Some(p.into_inner()),
        Err(std::sync::TryLockError::WouldBlock) => None,
    }
}

/// Round trips measured but not yet in the shared histogram.
struct PendingRtts {
    /// Samples (µs).
    samples: [f64; 1024],
    /// How many of `samples` are held.
    len: usize,
}

impl Default for PendingRtts {
    fn default() -> Self {
        Self {
            samples: [0.0; 1024],
            len: 0,
        }
    }
}

impl PendingRtts {
    /// Hold one round trip (µs). Beyond a second's worth at 1 kHz with the
    /// lock still taken, samples are dropped: these are statistics, and the
    /// session must not wait for them.
    fn push(&mut self, us: f64) {
        if let Some(slot) = self.samples.get_mut(self.len) {
            *slot = us;
            self.len += 1;
        }
    }

    /// Move the held samples into `h`.
    fn publish(&mut self, h: &mut crate::stats::Histogram) {
        for &us in &self.samples[..self.len] {
            h.record(us);
        }
        self.len = 0;
    }
}

/// Queue a session message; a refusal (a state out of range) is logged, not sent.
fn send(conn: &mut Connection, m: &Message) {
    if let Err(e) = conn.send(m) {
        warn!(event = "invalid-data", direction = "send", error = %e, "not sent");
    }
}

/// This side's own states the connection refused to send, in a row.
#[derive(Default)]
struct Refusals {
    streak: u32,
}

impl Refusals {
    /// Queue `m` as [`send`] does. The first refused state of a streak is
    /// logged with its value, not every one; when the connection closes on
    /// the streak (`link.max_invalid_streak` in a row, `PROTOCOL.md` §5),
    /// the fault that ends the session names the variable.
    fn send(&mut self, conn: &mut Connection, m: &Message) -> Option<Fault> {
        match conn.send(m) {
            Ok(()) => {
                if is_state(m) {
                    self.streak = 0;
                }
                None
            }
            Err(SendError::Invalid(v)) => {
                self.streak += 1;
                if self.streak == 1 {
                    warn!(event = "invalid-data", direction = "send", error = %v, "own state out of the session's range: not sent");
                }
                if !conn.is_closed() {
                    return None;
                }
                error!(event = "invalid-data", direction = "send", error = %v, streak = self.streak, "own state out of the session's range {} times in a row: closing", self.streak);
                Some(Fault::OwnStateInvalid {
                    variable: v.variable,
                    joint: u8::try_from(v.joint).unwrap_or(u8::MAX),
                })
            }
            Err(e) => {
                warn!(event = "invalid-data", direction = "send", error = %e, "not sent");
                None
            }
        }
    }
}

fn is_state(m: &Message) -> bool {
    matches!(
        m,
        Message::LeaderState(_)
            | Message::FollowerState(_)
            | Message::CartesianLeaderState(_)
            | Message::CartesianFollowerState(_)
    )
}
