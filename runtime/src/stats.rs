//! Allocation-free duration statistics: a log-bucketed histogram (four
//! buckets per octave, so a percentile is exact to within 19 %), plus the
//! exact maximum.

use serde::Serialize;

const BUCKETS: usize = 128;

/// Histogram of durations in microseconds.
#[derive(Debug, Clone, Copy)]
pub struct Histogram {
    counts: [u64; BUCKETS],
    total: u64,
    max_us: f64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self {
            counts: [0; BUCKETS],
            total: 0,
            max_us: 0.0,
        }
    }
}

fn bucket(us: f64) -> usize {
    if us <= 1.0 {
        return 0;
    }
    ((us.log2() * 4.0) as usize + 1).min(BUCKETS - 1)
}

fn upper(b: usize) -> f64 {
    if b == 0 {
        1.0
    } else {
        2f64.powf(b as f64 / 4.0)
    }
}

/// p50, p99 and max of a histogram (µs).
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Summary {
    /// Samples.
    pub count: u64,
    /// Median (µs, bucket upper bound).
    pub p50_us: f64,
    /// 99th percentile (µs, bucket upper bound).
    pub p99_us: f64,
    /// Maximum (µs, exact).
    pub max_us: f64,
}

impl Histogram {
    /// Add a sample (µs); negative values count as 0.
    pub fn record(&mut self, us: f64) {
        let us = us.max(0.0);
        self.counts[bucket(us)] += 1;
        self.total += 1;
        self.max_us = self.max_us.max(us);
    }

    fn percentile(&self, p: f64) -> f64 {
        if self.total == 0 {
            return 0.0;
        }
        let target = (p * self.total as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= target {
                return upper(b).min(self.max_us);
            }
        }
        self.max_us
    }

    /// p50, p99, max.
    pub fn summary(&self) -> Summary {
        Summary {
            count: self.total,
            p50_us: self.percentile(0.5),
            p99_us: self.percentile(0.99),
            max_us: self.max_us,
        }
    }
}

/// Statistics of a control loop.
#[derive(Debug, Clone, Copy, Default)]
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
#[derive(Debug, Clone, Copy, Default)]
pub struct LinkStats {
    /// Round-trip time (leader side: from the follower's echo of our timestamp).
    pub rtt: Histogram,
    /// Frames sent, received, rejected, invalid over all sessions.
    pub sent: u64,
    /// Frames received and accepted.
    pub received: u64,
    /// Frames rejected (bad MAC, replay, undecodable).
    pub rejected: u64,
    /// States received out of range.
    pub invalid: u64,
    /// Connections refused while a session was live.
    pub refused_connections: u64,
    /// Sessions established.
    pub sessions: u64,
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
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_within_a_bucket() {
        let mut h = Histogram::default();
        for i in 1..=1000 {
            h.record(i as f64);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert!(s.p50_us >= 500.0 && s.p50_us <= 500.0 * 1.19, "{s:?}");
        assert!(s.p99_us >= 990.0 && s.p99_us <= 1000.0, "{s:?}");
        assert_eq!(s.max_us, 1000.0);
        assert_eq!(Histogram::default().summary().p99_us, 0.0);
    }
}
