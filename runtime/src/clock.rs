//! The monotonic clock and absolute-deadline sleep of the control loops
//! (`clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`), shared by the daemons'
//! pacer and the bare reference of `teleop bench`. A relative sleep would add
//! the time between reading the clock and falling asleep to every period; an
//! absolute one does not.

use nix::errno::Errno;
use nix::sys::time::TimeSpec;
use nix::time::{clock_gettime, clock_nanosleep, ClockId, ClockNanosleepFlags};

const NS: i64 = 1_000_000_000;

/// `CLOCK_MONOTONIC` now (ns).
///
/// # Errors
/// The OS error of `clock_gettime` (never seen on Linux for this clock).
pub fn monotonic_ns() -> Result<i64, Errno> {
    let t = clock_gettime(ClockId::CLOCK_MONOTONIC)?;
    Ok(t.tv_sec() * NS + t.tv_nsec())
}

/// Sleep until `CLOCK_MONOTONIC` reads `ns` (returns at once if it already
/// has), retrying after signals.
///
/// # Errors
/// The OS error of `clock_nanosleep` other than `EINTR`.
pub fn sleep_until_ns(ns: i64) -> Result<(), Errno> {
    let t = TimeSpec::new(ns / NS, ns % NS);
    loop {
        match clock_nanosleep(
            ClockId::CLOCK_MONOTONIC,
            ClockNanosleepFlags::TIMER_ABSTIME,
            &t,
        ) {
            Err(Errno::EINTR) => continue,
            r => return r.map(drop),
        }
    }
}
