//! `[realtime]` and the link watchdog: parsing, validation, defaults, and
//! `apply` on the real system in the modes that cannot fail.

use teleop_runtime::config::{ConfigError, RealtimeMode, Scheduling, SimConfig};
use teleop_runtime::realtime;

fn parse(text: &str) -> Result<SimConfig, ConfigError> {
    SimConfig::parse(text, "<test>")
}

fn err(text: &str) -> String {
    parse(text).unwrap_err().to_string()
}

#[test]
fn defaults_are_try_fifo_80_locked_with_1_ns_slack() {
    let r = SimConfig::default().realtime;
    assert_eq!(r.mode, RealtimeMode::Try);
    assert_eq!(r.scheduling, Scheduling::Fifo);
    assert_eq!(
        (r.priority, r.cpu, r.lock_memory, r.timer_slack_ns),
        (80, None, true, 1)
    );
    let n = r.for_network();
    assert_eq!((n.priority, n.cpu, n.lock_memory), (79, None, false));
}

#[test]
fn every_key_parses() {
    let c = parse(
        "[realtime]\nmode = \"require\"\nscheduling = \"other\"\npriority = 1\ncpu = 1\nlock_memory = false\ntimer_slack_ns = 50000\nmiss_threshold_ms = 2.0\nmax_miss_streak = 3\n",
    )
    .unwrap();
    let r = &c.realtime;
    assert_eq!(r.mode, RealtimeMode::Require);
    assert_eq!(r.scheduling, Scheduling::Other);
    assert_eq!(
        (r.priority, r.cpu, r.lock_memory, r.timer_slack_ns),
        (1, Some(1), false, 50_000)
    );
    assert_eq!(r.for_network().priority, 1, "never below 1");
    assert_eq!(
        parse("[realtime]\nmode = \"off\"\n").unwrap().realtime.mode,
        RealtimeMode::Off
    );
}

#[test]
fn bad_values_name_the_key() {
    for (text, want) in [
        ("[realtime]\npriority = 0\n", "`realtime.priority` = 0"),
        ("[realtime]\npriority = 100\n", "`realtime.priority` = 100"),
        (
            "[realtime]\ntimer_slack_ns = 0\n",
            "`realtime.timer_slack_ns` = 0",
        ),
        ("[realtime]\ncpu = 5000\n", "`realtime.cpu` = 5000"),
        ("[link]\nwatchdog_ms = 2.0\n", "`link.watchdog_ms` = 2"),
    ] {
        let e = err(text);
        assert!(e.contains(want) && e.contains("<test>"), "{text}: {e}");
    }
    for (text, want) in [
        ("[realtime]\nmode = \"maybe\"\n", "maybe"),
        ("[realtime]\nscheduling = \"rr\"\n", "rr"),
        ("[realtime]\npriority = -1\n", "priority"),
        ("[realtime]\nlock_memroy = true\n", "lock_memroy"),
    ] {
        let e = err(text);
        assert!(e.contains(want), "{text}: {e}");
    }
}

#[test]
fn watchdog_default_follows_the_scheduling() {
    assert_eq!(SimConfig::default().watchdog_ms(), 50.0);
    assert_eq!(
        parse("[realtime]\nscheduling = \"other\"\n")
            .unwrap()
            .watchdog_ms(),
        250.0
    );
    assert_eq!(
        parse("[realtime]\nmode = \"off\"\n").unwrap().watchdog_ms(),
        250.0
    );
    assert_eq!(
        parse("[link]\nwatchdog_ms = 120.0\n")
            .unwrap()
            .watchdog_ms(),
        120.0
    );
    // an absent key stays absent when the configuration is shown
    let shown = toml::to_string(&SimConfig::default()).unwrap();
    assert!(!shown.contains("watchdog_ms"), "{shown}");
    assert_eq!(parse(&shown).unwrap().watchdog_ms(), 50.0);
}

#[test]
fn apply_off_changes_nothing_and_try_never_fails() {
    let off = parse("[realtime]\nmode = \"off\"\ncpu = 0\n")
        .unwrap()
        .realtime;
    let a = std::thread::spawn(move || realtime::apply(&off, "off-test"))
        .join()
        .unwrap()
        .unwrap();
    assert_eq!(
        (a.priority, a.cpu, a.memory_locked, a.timer_slack_ns),
        (None, None, false, None)
    );
    assert!(a.failed.is_empty());

    // Whatever this host permits, "try" goes on; a core that does not exist is
    // refused and named, not an error.
    let t = parse("[realtime]\ncpu = 1023\nlock_memory = false\n")
        .unwrap()
        .realtime;
    let a = std::thread::spawn(move || realtime::apply(&t, "try-test"))
        .join()
        .unwrap()
        .unwrap();
    eprintln!("in effect: {}; refused: {:?}", a.describe(), a.failed);
    assert_eq!(a.cpu, None);
    assert!(
        a.failed.iter().any(|f| f.contains("realtime.cpu = 1023")),
        "{:?}",
        a.failed
    );
}

#[test]
fn require_refuses_a_core_that_does_not_exist() {
    let r = parse("[realtime]\nmode = \"require\"\ncpu = 1023\nlock_memory = false\n")
        .unwrap()
        .realtime;
    let e = std::thread::spawn(move || realtime::apply(&r, "require-test"))
        .join()
        .unwrap()
        .unwrap_err();
    let msg = e.to_string();
    eprintln!("{msg}");
    assert!(
        msg.contains("require-test")
            && msg.contains("pinning to cpu 1023")
            && msg.contains("allowed: "),
        "{msg}"
    );
}
