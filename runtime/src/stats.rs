//! Allocation-free duration statistics: an HdrHistogram (`hdrhistogram`
//! crate) preallocated at construction for 1 ns ..= 60 s with 3 significant
//! digits, so a percentile is exact to 0.1 % and recording never allocates,
//! plus the exact maximum.

use serde::Serialize;

/// Smallest value told apart (ns).
const LOWEST_NS: u64 = 1;
/// Largest value recorded (ns); longer durations are recorded as this.
const HIGHEST_NS: u64 = 60_000_000_000;
/// Significant decimal digits kept.
const SIGNIFICANT_DIGITS: u8 = 3;

/// Histogram of durations, recorded in microseconds and kept in whole nanoseconds.
///
/// Construction allocates its counts (about 220 KiB) once; [`Histogram::record`]
/// and [`Histogram::summary`] never allocate. Samples outside 0 ..= 60 s are
/// clamped into it.
#[derive(Clone)]
pub struct Histogram {
    h: hdrhistogram::Histogram<u64>,
    max_us: f64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self {
            // The bounds are constants that satisfy `new_with_bounds`'
            // preconditions (low ≥ 1, high ≥ 2 low, sigfig ≤ 5); a unit test checks them.
            h: hdrhistogram::Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGNIFICANT_DIGITS)
                .expect("constant histogram bounds are valid"),
            max_us: 0.0,
        }
    }
}

impl std::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // The counts array is tens of thousands of entries: show the summary.
        f.debug_tuple("Histogram").field(&self.summary()).finish()
    }
}

/// Percentiles and maximum of a histogram (µs).
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Summary {
    /// Samples.
    pub count: u64,
    /// Median (µs, within 0.1 %).
    pub p50_us: f64,
    /// 99th percentile (µs, within 0.1 %).
    pub p99_us: f64,
    /// 99.9th percentile (µs, within 0.1 %).
    pub p999_us: f64,
    /// Maximum (µs, exact to 1 ns).
    pub max_us: f64,
}

impl Histogram {
    /// Add a sample (µs). Negative and NaN values count as 0, values above
    /// 60 s as 60 s. Never allocates.
    pub fn record(&mut self, us: f64) {
        let ns = (us.max(0.0) * 1e3).round().min(HIGHEST_NS as f64) as u64;
        self.h.saturating_record(ns);
        self.max_us = self.max_us.max(ns as f64 / 1e3);
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.h.len()
    }

    /// p50, p99, p99.9 (each the upper end of its 0.1 % bucket, at most the
    /// maximum) and the exact maximum, in one scan. Never allocates.
    pub fn summary(&self) -> Summary {
        if self.h.is_empty() {
            return Summary::default();
        }
        let mut q = self
            .h
            .value_at_quantiles([0.5, 0.99, 0.999])
            .map(|ns| (ns as f64 / 1e3).min(self.max_us));
        let mut next = || q.next().unwrap_or(self.max_us);
        Summary {
            count: self.h.len(),
            p50_us: next(),
            p99_us: next(),
            p999_us: next(),
            max_us: self.max_us,
        }
    }
}

/// Statistics of a control loop.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    /// Time between successive tick starts.
    pub period: Histogram,
    /// How late each tick started after its deadline.
    pub lateness: Histogram,
    /// Ticks that started later than the miss threshold.
    pub misses: u64,
    /// Ticks skipped to resynchronise after a stall.
    pub skipped: u64,
}

/// What `/status` and reports show of a loop.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct LoopSummary {
    /// Tick period.
    pub period: Summary,
    /// Lateness after the absolute deadline.
    pub lateness: Summary,
    /// Deadline misses.
    pub misses: u64,
    /// Ticks skipped after stalls.
    pub skipped: u64,
}

impl LoopStats {
    /// Summaries.
    pub fn summary(&self) -> LoopSummary {
        LoopSummary {
            period: self.period.summary(),
            lateness: self.lateness.summary(),
            misses: self.misses,
            skipped: self.skipped,
        }
    }
}

/// Statistics of a link.
#[derive(Debug, Clone, Default)]
pub struct LinkStats {
    /// Round-trip time (leader side: from the follower's echo of our timestamp).
    pub rtt: Histogram,
    /// Frames sent, received, rejected, invalid over all sessions.
    pub sent: u64,
    /// Frames received and accepted.
    pub received: u64,
    /// Frames rejected (bad tag, replay, undecodable).
    pub rejected: u64,
    /// States received out of range.
    pub invalid: u64,
    /// Connections refused while a session was live.
    pub refused_connections: u64,
    /// Sessions established.
    pub sessions: u64,
    /// UDP sessions: datagrams refused as already received (duplicated or replayed).
    pub duplicates: u64,
    /// UDP sessions: datagrams refused as older than the replay window.
    pub too_old: u64,
    /// UDP sessions: datagrams accepted out of order.
    pub reordered: u64,
    /// UDP sessions: datagram nonces skipped by a newer one (lost, or late).
    pub skipped: u64,
    /// UDP sessions: state datagrams the kernel did not send.
    pub unsent: u64,
}

/// What `/status` and reports show of a link.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct LinkSummary {
    /// Round-trip time.
    pub rtt: Summary,
    /// Frames sent.
    pub sent: u64,
    /// Frames received.
    pub received: u64,
    /// Frames rejected.
    pub rejected: u64,
    /// States out of range.
    pub invalid: u64,
    /// Connections refused while busy.
    pub refused_connections: u64,
    /// Sessions established.
    pub sessions: u64,
    /// Datagrams refused as duplicates or replays (UDP; harmless, not in the rejection streak).
    pub duplicates: u64,
    /// Datagrams refused as older than the replay window (UDP).
    pub too_old: u64,
    /// Datagrams accepted out of order (UDP).
    pub reordered: u64,
    /// Datagram nonces skipped by a newer one: lost, or arriving later (UDP).
    pub skipped: u64,
    /// State datagrams the kernel did not send (UDP).
    pub unsent: u64,
}

impl LinkStats {
    /// Summaries.
    pub fn summary(&self) -> LinkSummary {
        LinkSummary {
            rtt: self.rtt.summary(),
            sent: self.sent,
            received: self.received,
            rejected: self.rejected,
            invalid: self.invalid,
            refused_connections: self.refused_connections,
            sessions: self.sessions,
            duplicates: self.duplicates,
            too_old: self.too_old,
            reordered: self.reordered,
            skipped: self.skipped,
            unsent: self.unsent,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_exact_to_a_tenth_of_a_percent() {
        let mut h = Histogram::default();
        for i in 1..=10_000 {
            h.record(i as f64 / 10.0);
        }
        let s = h.summary();
        assert_eq!(s.count, 10_000);
        for (got, want) in [(s.p50_us, 500.0), (s.p99_us, 990.0), (s.p999_us, 999.0)] {
            assert!(got >= want && got <= want * 1.001, "{got} vs {want}: {s:?}");
        }
        assert_eq!(s.max_us, 1000.0);
        assert_eq!(Histogram::default().summary(), Summary::default());
    }

    #[test]
    fn sub_microsecond_and_long_samples() {
        let mut h = Histogram::default();
        h.record(0.25);
        let s = h.summary();
        assert!((s.p50_us - 0.25).abs() < 1e-3, "{s:?}");
        h.record(12.5e6);
        assert_eq!(h.summary().max_us, 12.5e6);
    }

    #[test]
    fn out_of_range_samples_are_clamped_not_lost() {
        let mut h = Histogram::default();
        for us in [-5.0, f64::NAN, 0.0, 1e12, f64::INFINITY] {
            h.record(us);
        }
        let s = h.summary();
        assert_eq!(s.count, 5);
        assert_eq!(s.max_us, 60e6);
        assert_eq!(s.p50_us, 0.0);
        assert!(s.p999_us <= s.max_us);
    }

    #[test]
    fn percentiles_never_exceed_the_exact_maximum() {
        let mut h = Histogram::default();
        h.record(1234.567);
        let s = h.summary();
        assert_eq!(
            (s.p50_us, s.p99_us, s.p999_us, s.max_us),
            (1234.567, 1234.567, 1234.567, 1234.567)
        );
    }
}
