//! The set-up's decision logic against a fake system, and `apply` on this host.

use super::*;
use std::cell::RefCell;

/// A system that refuses what it is told to and records the calls.
#[derive(Default)]
struct Fake {
    refuse: Vec<(Step, Errno)>,
    calls: RefCell<Vec<Step>>,
}

impl Fake {
    fn answer(&self, s: Step) -> Result<(), Errno> {
        self.calls.borrow_mut().push(s);
        self.refuse
            .iter()
            .find(|(r, _)| *r == s)
            .map_or(Ok(()), |(_, e)| Err(*e))
    }
}

impl System for Fake {
    fn pin(&self, _: usize) -> Result<(), Errno> {
        self.answer(Step::Affinity)
    }
    fn lock_memory(&self) -> Result<(), Errno> {
        self.answer(Step::LockMemory)
    }
    fn set_fifo(&self, _: u8) -> Result<(), Errno> {
        self.answer(Step::Fifo)
    }
    fn set_timer_slack(&self, _: u64) -> Result<(), Errno> {
        self.answer(Step::TimerSlack)
    }
    fn is_realtime(&self) -> bool {
        false
    }
    fn soft_limit(&self, limit: Limit) -> Option<u64> {
        Some(match limit {
            Limit::RtPrio => 0,
            Limit::MemLock => 65536,
        })
    }
    fn allowed_cpus(&self) -> Vec<usize> {
        vec![0, 1]
    }
}

fn cfg(mode: RealtimeMode) -> RealtimeConfig {
    RealtimeConfig {
        mode,
        cpu: Some(1),
        ..RealtimeConfig::default()
    }
}

fn refusing(refuse: &[(Step, Errno)]) -> Fake {
    Fake {
        refuse: refuse.to_vec(),
        ..Fake::default()
    }
}

#[test]
fn off_touches_nothing() {
    let sys = Fake::default();
    let a = apply_with(&sys, &cfg(RealtimeMode::Off), "t").unwrap();
    assert!(sys.calls.borrow().is_empty());
    assert_eq!(
        (
            a.scheduling,
            a.priority,
            a.cpu,
            a.memory_locked,
            a.timer_slack_ns
        ),
        (Scheduling::Other, None, None, false, None)
    );
    assert!(a.failed.is_empty());
    // and on the real system
    let a = apply(&cfg(RealtimeMode::Off), "t").unwrap();
    assert_eq!((a.priority, a.cpu, a.memory_locked), (None, None, false));
}

#[test]
fn every_step_when_permitted() {
    let sys = Fake::default();
    let a = apply_with(&sys, &cfg(RealtimeMode::Require), "t").unwrap();
    assert_eq!(
        *sys.calls.borrow(),
        [
            Step::Affinity,
            Step::LockMemory,
            Step::Fifo,
            Step::TimerSlack
        ]
    );
    assert_eq!(
        (
            a.scheduling,
            a.priority,
            a.cpu,
            a.memory_locked,
            a.timer_slack_ns
        ),
        (Scheduling::Fifo, Some(80), Some(1), true, Some(1))
    );
    assert_eq!(
        a.describe(),
        "SCHED_FIFO 80, cpu 1, memory locked, timer slack 1 ns"
    );
}

#[test]
fn try_never_errors_and_lists_what_was_refused() {
    let all = [
        (Step::Affinity, Errno::EINVAL),
        (Step::LockMemory, Errno::ENOMEM),
        (Step::Fifo, Errno::EPERM),
        (Step::TimerSlack, Errno::EINVAL),
    ];
    let sys = refusing(&all);
    let a = apply_with(&sys, &cfg(RealtimeMode::Try), "leader-control").unwrap();
    assert_eq!(sys.calls.borrow().len(), 4, "try goes on after a refusal");
    assert_eq!(a.failed.len(), 4, "{:?}", a.failed);
    assert_eq!(
        (
            a.scheduling,
            a.priority,
            a.cpu,
            a.memory_locked,
            a.timer_slack_ns
        ),
        (Scheduling::Other, None, None, false, None)
    );
    assert!(a.failed[2].contains("CAP_SYS_NICE"), "{}", a.failed[2]);
    // a partial refusal keeps the rest
    let sys = refusing(&[(Step::Fifo, Errno::EPERM)]);
    let a = apply_with(&sys, &cfg(RealtimeMode::Try), "t").unwrap();
    assert_eq!((a.priority, a.memory_locked), (None, true));
    assert_eq!(
        a.describe(),
        "SCHED_OTHER, cpu 1, memory locked, timer slack 1 ns"
    );
}

#[test]
fn require_names_the_capability_or_rlimit_to_grant() {
    let sys = refusing(&[(Step::Fifo, Errno::EPERM)]);
    let e = apply_with(&sys, &cfg(RealtimeMode::Require), "leader-control").unwrap_err();
    let msg = e.to_string();
    eprintln!("{msg}");
    assert_eq!(e.step, Step::Fifo);
    for want in [
        "leader-control",
        "SCHED_FIFO priority 80",
        "EPERM",
        "CAP_SYS_NICE",
        "RLIMIT_RTPRIO to at least 80",
        "now 0",
        "realtime.mode = \"try\"",
    ] {
        assert!(msg.contains(want), "missing {want:?} in {msg}");
    }

    let sys = refusing(&[(Step::LockMemory, Errno::EPERM)]);
    let msg = apply_with(&sys, &cfg(RealtimeMode::Require), "t")
        .unwrap_err()
        .to_string();
    eprintln!("{msg}");
    for want in [
        "mlockall",
        "CAP_IPC_LOCK",
        "RLIMIT_MEMLOCK",
        "now 65536 bytes",
    ] {
        assert!(msg.contains(want), "missing {want:?} in {msg}");
    }
    assert_eq!(
        *sys.calls.borrow(),
        [Step::Affinity, Step::LockMemory],
        "require stops at the first refusal"
    );

    let sys = refusing(&[(Step::Affinity, Errno::EINVAL)]);
    let msg = apply_with(&sys, &cfg(RealtimeMode::Require), "t")
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("realtime.cpu = 1") && msg.contains("allowed: 0, 1"),
        "{msg}"
    );
}

#[test]
fn other_scheduling_asks_for_no_priority() {
    let sys = Fake::default();
    let c = RealtimeConfig {
        scheduling: Scheduling::Other,
        ..cfg(RealtimeMode::Require)
    };
    let a = apply_with(&sys, &c, "t").unwrap();
    assert!(!sys.calls.borrow().contains(&Step::Fifo));
    assert_eq!((a.scheduling, a.priority), (Scheduling::Other, None));
}

#[test]
fn try_on_this_host_never_errors() {
    // Whatever the privileges of the test: no error, and what is in
    // effect is consistent with what was refused.
    let c = RealtimeConfig {
        lock_memory: false, // process-wide: leave the test harness alone
        cpu: Some(0),
        ..RealtimeConfig::default()
    };
    let a = std::thread::spawn(move || apply(&c, "test-rt"))
        .join()
        .unwrap()
        .unwrap();
    eprintln!("in effect: {} (refused: {:?})", a.describe(), a.failed);
    if a.priority.is_some() {
        assert_eq!(a.scheduling, Scheduling::Fifo);
    } else {
        assert!(a.failed.iter().any(|f| f.contains("SCHED_FIFO")), "{a:?}");
    }
}
