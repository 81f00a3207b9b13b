//! What the control thread publishes each tick: the [`Status`] snapshot
//! for the operator endpoint, the recording's tick record and the
//! simulator's ground truth. Wait-free: a triple buffer and a ring.

use super::{Node, Side};
use crate::bridge::Status;
use crate::record::{Record, TickRecord};
use teleop_protocol::safety::Fault;

impl<S: Side> Node<S> {
    /// Publish this tick: the status snapshot the endpoint reads, the
    /// recording's tick record, the simulator's truth.
    pub(super) fn publish(&mut self, now_us: u64, finished: bool) {
        // Percentiles scan the histogram: refresh them every 100 ticks; counters stay live.
        if self.ticks.is_multiple_of(100) || finished {
            self.summary = self.stats.summary();
        }
        self.summary.misses = self.stats.misses;
        self.summary.skipped = self.stats.skipped;
        self.ticks += 1;
        let status = Status {
            time_us: now_us,
            link: self.safety.link(),
            amplifiers: self.safety.amplifiers(),
            holding: self.hold_until_us.is_some(),
            read: self.safety.read(),
            teleoperating: self.safety.teleoperating(),
            aligning: self.safety.aligning(),
            fault: self.safety.fault(),
            latest_fault: latest_fault(self.safety.fault(), self.last_fault),
            station_fault: self.station_fault,
            loop_stats: self.summary,
            dropped_logs: self.dropped_logs,
            dropped_records: self.ports.record.as_ref().map(|_| self.dropped_records),
            joints: self.side.joints(),
            ack: self.ack,
            acks: self.acks,
            gains_ack: self.gains_ack,
            gains_acks: self.gains_acks,
            gains: self.retune.as_ref().map(|r| r.status(self.gains_time_us)),
            finished,
        };
        let truth = self.side.truth();
        if self.ports.record.is_some() {
            let t = self.last_tick;
            let tick = TickRecord {
                time_us: now_us,
                tick: self.ticks - 1,
                link: status.link,
                amplifiers: status.amplifiers,
                holding: status.holding,
                read: status.read,
                teleoperating: status.teleoperating,
                fault: status.fault.map(|(f, _)| f),
                joints: status.joints,
                lateness_us: t.late.as_secs_f64() * 1e6,
                period_us: t.elapsed.as_secs_f64() * 1e6,
                misses: self.stats.misses,
                skipped: self.stats.skipped,
                rtt_us: self.rtt_us.take(),
                dropped: self.dropped_records,
                truth,
                gains: status.gains.map(|g| (g.current, g.progress)),
            };
            self.record(Record::Tick(tick));
        }
        self.ports.status.write(status);
        if let (Some(t), Some(truth)) = (self.ports.truth.as_mut(), truth) {
            t.write(truth);
        }
    }
}

/// The latest fault raised, if it is not the latched one and came after
/// it: a later, often more serious cause (a stall during the hold, a
/// panic) the latched first cause would hide. The link going down after
/// a latched fault is left out: it follows from the first (this side's
/// own close for a control failure comes back as a link loss).
fn latest_fault(
    latched: Option<(Fault, u64)>,
    latest: Option<(Fault, u64)>,
) -> Option<(Fault, u64)> {
    match (latched, latest) {
        (_, Some((Fault::ConnectionLost | Fault::Closed(_), _))) => None,
        (Some((f0, t0)), Some((f, t))) if t >= t0 && (f, t) != (f0, t0) => Some((f, t)),
        _ => None,
    }
}
