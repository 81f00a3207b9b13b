//! The control loop's clock: absolute-deadline pacing ([`Pacer`]), the step
//! the controllers integrate after a late tick, and the wake-up of the
//! network task ([`Waker`]). Apart from [`super::Node::step`], so tests drive a
//! node in simulated time with any lateness they want to inject.

use std::os::unix::net::UnixDatagram;
use std::time::Duration;

/// The correction step (s) the controllers take after a tick `elapsed` (s)
/// after the previous one, at control period `period` (s): the measured step,
/// but never more than two periods, because beyond that the observers'
/// forward-Euler poles leave the unit circle. The stations get `elapsed` as
/// well and carry their observers' prediction over the rest of a longer gap
/// (`teleop_control::spo::Spo::propagate`), so the clamp does not hide the
/// gap from them; gaps past `max_stall` power the loop down. The simulated
/// plants move on by the whole `elapsed`.
#[must_use]
pub fn controller_step(elapsed: f64, period: f64) -> f64 {
    elapsed.clamp(0.25 * period, 2.0 * period)
}

/// Timing of one tick, from the [`Pacer`] (or a test).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickTime {
    /// How late the tick started after its deadline.
    pub late: Duration,
    /// Time since the previous tick started (the period for the first).
    pub elapsed: Duration,
    /// Ticks skipped to resynchronise after a stall.
    pub skipped: u64,
}

/// Absolute-deadline pacing on `CLOCK_MONOTONIC` ([`crate::clock`]): sleeps
/// to each deadline; after a stall it resynchronises instead of bursting
/// through the missed ticks.
#[derive(Debug)]
pub struct Pacer {
    period_ns: i64,
    deadline_ns: i64,
    last_start_ns: Option<i64>,
}

/// `CLOCK_MONOTONIC` (ns); it cannot fail on Linux, and a failure would read
/// as a stall, never as a tick on time.
fn now_ns() -> i64 {
    crate::clock::monotonic_ns().unwrap_or(i64::MAX / 2)
}

fn duration_ns(ns: i64) -> Duration {
    Duration::from_nanos(u64::try_from(ns).unwrap_or(0))
}

impl Pacer {
    /// The first deadline is one period from now.
    pub fn new(period: Duration) -> Self {
        let period_ns = i64::try_from(period.as_nanos()).unwrap_or(i64::MAX).max(1);
        Self {
            period_ns,
            deadline_ns: now_ns() + period_ns,
            last_start_ns: None,
        }
    }

    /// Sleep until the next deadline and time the tick that starts.
    pub fn wait(&mut self) -> TickTime {
        // An error other than EINTR cannot happen with a valid absolute time;
        // if it did, the tick starts at once and its lateness shows it.
        let _starts_now = crate::clock::sleep_until_ns(self.deadline_ns);
        let start = now_ns();
        let late = (start - self.deadline_ns).max(0);
        let elapsed = self
            .last_start_ns
            .map_or(self.period_ns, |p| (start - p).max(0));
        self.last_start_ns = Some(start);
        let mut skipped = 0;
        if late > self.period_ns {
            skipped = (late / self.period_ns) as u64;
            self.deadline_ns = start;
        }
        self.deadline_ns += self.period_ns;
        TickTime {
            late: duration_ns(late),
            elapsed: duration_ns(elapsed),
            skipped,
        }
    }

    /// The next deadline (`CLOCK_MONOTONIC`, ns).
    pub fn deadline_ns(&self) -> i64 {
        self.deadline_ns
    }

    /// Move the next deadline, and every one after it, by `ns` (either
    /// sign): how a clock is phase-locked to another (a paced hardware
    /// driver to the daemon's sends, HARDWARE.md §3).
    pub fn shift(&mut self, ns: i64) {
        self.deadline_ns = self.deadline_ns.saturating_add(ns);
    }
}

/// Wakes the network task when a state is ready: one datagram on a Unix
/// socket pair, sent without blocking. A syscall, no allocation, no lock.
#[derive(Debug)]
pub struct Waker(UnixDatagram);

impl Waker {
    /// A waker and the socket the network task waits on (both non-blocking).
    ///
    /// # Errors
    /// If the socket pair cannot be made.
    pub fn pair() -> std::io::Result<(Self, UnixDatagram)> {
        let (tx, rx) = UnixDatagram::pair()?;
        tx.set_nonblocking(true)?;
        rx.set_nonblocking(true)?;
        Ok((Self(tx), rx))
    }

    pub(super) fn wake(&self) {
        // A full socket buffer means wake-ups are already pending; a closed
        // one means the network task is gone, which the staleness watchdog
        // and the link-lost flag handle. Neither is an error here.
        if let Err(e) = self.0.send(&[1]) {
            debug_assert!(e.kind() != std::io::ErrorKind::InvalidInput);
        }
    }
}
