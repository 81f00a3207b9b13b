//! Real-time set-up of a daemon's threads (`[realtime]`): `SCHED_FIFO` at a
//! priority, pinning to a core, locking memory and timer slack.
//!
//! [`apply`] runs on the thread it sets up: the control thread at start, and
//! every thread of the tokio runtime built by [`runtime`] (one priority below).
//! What the system refuses is, by `mode`: an error naming the capability or
//! rlimit to grant (`"require"`), one warning and carry on (`"try"`), or never
//! asked (`"off"`). [`Applied`] says what is in effect; `/status` shows it.

use crate::config::{RealtimeConfig, RealtimeMode, Scheduling};
use nix::errno::Errno;
use serde::Serialize;
use std::sync::OnceLock;
use tracing::{info, warn};

/// A step of the set-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Step {
    /// Pin the thread to `cpu` (`sched_setaffinity`).
    Affinity,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    LockMemory,
    /// `SCHED_FIFO` at `priority` (`pthread_setschedparam`).
    Fifo,
    /// `PR_SET_TIMERSLACK` to `timer_slack_ns`.
    TimerSlack,
}

/// A step the system refused, with what to grant or change.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{thread}: {what} refused ({errno}): {remedy}")]
pub struct RealtimeError {
    /// Thread that asked.
    pub thread: String,
    /// The step.
    pub step: Step,
    /// What was asked, e.g. `SCHED_FIFO priority 80`.
    pub what: String,
    /// The system's answer.
    pub errno: Errno,
    /// The capability or rlimit to grant, or the setting to change.
    pub remedy: String,
}

/// What a thread's set-up put in effect.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Applied {
    /// Thread name.
    pub thread: String,
    /// `realtime.mode` it was set up under.
    pub mode: RealtimeMode,
    /// Scheduling policy in effect (`"fifo"` also for an inherited real-time policy).
    pub scheduling: Scheduling,
    /// `SCHED_FIFO` priority set, if that step succeeded.
    pub priority: Option<u8>,
    /// Core the thread is pinned to, if that step succeeded.
    pub cpu: Option<usize>,
    /// The process's memory is locked (set by this thread).
    pub memory_locked: bool,
    /// Timer slack set (ns), if that step succeeded.
    pub timer_slack_ns: Option<u64>,
    /// Steps refused under `"try"`, each naming what to grant.
    pub failed: Vec<String>,
}

impl Applied {
    /// One line for logs and reports, e.g. `SCHED_FIFO 80, cpu 1, memory locked, timer slack 1 ns`.
    pub fn describe(&self) -> String {
        let mut parts = vec![match (self.scheduling, self.priority) {
            (Scheduling::Fifo, Some(p)) => format!("SCHED_FIFO {p}"),
            (Scheduling::Fifo, None) => "real-time policy (inherited)".to_string(),
            (Scheduling::Other, _) => "SCHED_OTHER".to_string(),
        }];
        if let Some(c) = self.cpu {
            parts.push(format!("cpu {c}"));
        }
        if self.memory_locked {
            parts.push("memory locked".into());
        }
        if let Some(ns) = self.timer_slack_ns {
            parts.push(format!("timer slack {ns} ns"));
        }
        if self.mode == RealtimeMode::Off {
            parts.push("realtime.mode = \"off\"".into());
        }
        parts.join(", ")
    }
}

/// What `/status` shows of the real-time set-up.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RealtimeReport {
    /// The control thread.
    pub control: Applied,
    /// The network (tokio) threads; absent when the runtime was not built by [`runtime`].
    pub network: Option<Applied>,
}

/// The soft rlimits the remedies quote.
#[derive(Debug, Clone, Copy)]
enum Limit {
    RtPrio,
    MemLock,
}

/// The system calls of the set-up, behind a trait so the decision logic can
/// be tested without lacking privileges.
trait System {
    fn pin(&self, cpu: usize) -> Result<(), Errno>;
    fn lock_memory(&self) -> Result<(), Errno>;
    fn set_fifo(&self, priority: u8) -> Result<(), Errno>;
    fn set_timer_slack(&self, ns: u64) -> Result<(), Errno>;
    /// Whether the calling thread runs under a real-time policy.
    fn is_realtime(&self) -> bool;
    /// Soft limit; `None` = unlimited or unknown.
    fn soft_limit(&self, limit: Limit) -> Option<u64>;
    /// Cores this process may run on.
    fn allowed_cpus(&self) -> Vec<usize>;
}

/// The running Linux kernel.
struct Linux;

impl System for Linux {
    fn pin(&self, cpu: usize) -> Result<(), Errno> {
        let mut set = nix::sched::CpuSet::new();
        set.set(cpu)?;
        nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set)
    }

    fn lock_memory(&self) -> Result<(), Errno> {
        use nix::sys::mman::{mlockall, MlockAllFlags};
        mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE)
    }

    fn set_fifo(&self, priority: u8) -> Result<(), Errno> {
        use thread_priority::{
            set_thread_priority_and_policy, thread_native_id, Error, RealtimeThreadSchedulePolicy,
            ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
        };
        let value = ThreadPriorityValue::try_from(priority).map_err(|_| Errno::EINVAL)?;
        set_thread_priority_and_policy(
            thread_native_id(),
            ThreadPriority::Crossplatform(value),
            ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
        )
        .map_err(|e| match e {
            Error::OS(code) => Errno::from_raw(code),
            _ => Errno::EINVAL,
        })
    }

    fn set_timer_slack(&self, ns: u64) -> Result<(), Errno> {
        nix::sys::prctl::set_timerslack(ns)
    }

    fn is_realtime(&self) -> bool {
        matches!(
            thread_priority::thread_schedule_policy(),
            Ok(thread_priority::ThreadSchedulePolicy::Realtime(_))
        )
    }

    fn soft_limit(&self, limit: Limit) -> Option<u64> {
        use nix::sys::resource::{getrlimit, Resource, RLIM_INFINITY};
        let r = match limit {
            Limit::RtPrio => Resource::RLIMIT_RTPRIO,
            Limit::MemLock => Resource::RLIMIT_MEMLOCK,
        };
        getrlimit(r)
            .ok()
            .map(|(soft, _)| soft)
            .filter(|&s| s != RLIM_INFINITY)
    }

    fn allowed_cpus(&self) -> Vec<usize> {
        let Ok(set) = nix::sched::sched_getaffinity(nix::unistd::Pid::from_raw(0)) else {
            return Vec::new();
        };
        (0..nix::sched::CpuSet::count())
            .filter(|&c| set.is_set(c).unwrap_or(false))
            .collect()
    }
}

fn limit_text(v: Option<u64>) -> String {
    v.map_or("unlimited".into(), |v| v.to_string())
}

/// What to grant or change so that `step` is permitted.
fn remedy(sys: &impl System, step: Step, errno: Errno, cfg: &RealtimeConfig) -> String {
    let or_try = "or set realtime.mode = \"try\" to run without it";
    match (step, errno) {
        (Step::Fifo, Errno::EPERM) => format!(
            "grant CAP_SYS_NICE (e.g. `setcap cap_sys_nice+ep BINARY`) or raise RLIMIT_RTPRIO to at least {} \
             (now {}: `ulimit -r`, `rtprio` in /etc/security/limits.conf, LimitRTPRIO= under systemd); \
             if it already runs as root, the cgroup has no real-time budget (cpu.rt_runtime_us); {or_try}",
            cfg.priority,
            limit_text(sys.soft_limit(Limit::RtPrio)),
        ),
        (Step::Fifo, _) => format!(
            "realtime.priority = {} is not a SCHED_FIFO priority this kernel accepts; {or_try}",
            cfg.priority
        ),
        (Step::LockMemory, Errno::EPERM | Errno::ENOMEM | Errno::EAGAIN) => format!(
            "grant CAP_IPC_LOCK or raise RLIMIT_MEMLOCK to unlimited (now {} bytes: `ulimit -l unlimited`, \
             `memlock` in /etc/security/limits.conf, LimitMEMLOCK=infinity under systemd); \
             or set realtime.lock_memory = false",
            limit_text(sys.soft_limit(Limit::MemLock)),
        ),
        (Step::Affinity, Errno::EPERM) => {
            format!("grant CAP_SYS_NICE, or remove realtime.cpu; {or_try}")
        }
        (Step::Affinity, _) => {
            let allowed: Vec<String> = sys
                .allowed_cpus()
                .iter()
                .map(ToString::to_string)
                .collect();
            format!(
                "realtime.cpu = {} is not a core this process may run on (allowed: {}); set one of those or remove the key",
                cfg.cpu.unwrap_or_default(),
                allowed.join(", ")
            )
        }
        (Step::LockMemory | Step::TimerSlack, _) => format!("the kernel refused; {or_try}"),
    }
}

/// Set up the calling thread as `cfg` says; `thread` names it in messages.
///
/// Under `"off"` nothing is touched. Under `"try"` it never fails: refused
/// steps are listed in [`Applied::failed`]. Under `"require"` the first refused
/// step is returned as the error (steps before it stay applied).
///
/// # Errors
/// [`RealtimeError`] under `"require"`, naming the capability or rlimit to grant.
pub fn apply(cfg: &RealtimeConfig, thread: &str) -> Result<Applied, RealtimeError> {
    apply_with(&Linux, cfg, thread)
}

fn apply_with(
    sys: &impl System,
    cfg: &RealtimeConfig,
    thread: &str,
) -> Result<Applied, RealtimeError> {
    let mut a = Applied {
        thread: thread.into(),
        mode: cfg.mode,
        scheduling: Scheduling::Other,
        priority: None,
        cpu: None,
        memory_locked: false,
        timer_slack_ns: None,
        failed: Vec::new(),
    };
    if cfg.mode != RealtimeMode::Off {
        let mut step = |step: Step, what: String, r: Result<(), Errno>| match r {
            Ok(()) => Ok(true),
            Err(errno) => {
                let e = RealtimeError {
                    thread: thread.into(),
                    step,
                    what,
                    errno,
                    remedy: remedy(sys, step, errno, cfg),
                };
                if cfg.mode == RealtimeMode::Require {
                    Err(e)
                } else {
                    a.failed.push(e.to_string());
                    Ok(false)
                }
            }
        };
        let mut done = [false; 4];
        if let Some(cpu) = cfg.cpu {
            done[0] = step(
                Step::Affinity,
                format!("pinning to cpu {cpu}"),
                sys.pin(cpu),
            )?;
        }
        if cfg.lock_memory {
            done[1] = step(
                Step::LockMemory,
                "mlockall(MCL_CURRENT | MCL_FUTURE)".into(),
                sys.lock_memory(),
            )?;
        }
        if cfg.scheduling == Scheduling::Fifo {
            done[2] = step(
                Step::Fifo,
                format!("SCHED_FIFO priority {}", cfg.priority),
                sys.set_fifo(cfg.priority),
            )?;
        }
        done[3] = step(
            Step::TimerSlack,
            format!("timer slack {} ns", cfg.timer_slack_ns),
            sys.set_timer_slack(cfg.timer_slack_ns),
        )?;
        a.cpu = cfg.cpu.filter(|_| done[0]);
        a.memory_locked = done[1];
        a.priority = done[2].then_some(cfg.priority);
        a.timer_slack_ns = done[3].then_some(cfg.timer_slack_ns);
    }
    if a.priority.is_some() || sys.is_realtime() {
        a.scheduling = Scheduling::Fifo;
    }
    Ok(a)
}

/// Log a thread's set-up at start: info when complete, one warning naming
/// what was refused otherwise. `fifo_watchdog`: the link watchdog is the
/// 50 ms default chosen for `SCHED_FIFO`, which the warning then points out.
pub fn log(a: &Applied, fifo_watchdog: bool) {
    if a.failed.is_empty() {
        info!(event = "realtime", thread = %a.thread, mode = ?a.mode, applied = %a.describe(), "real-time set-up");
    } else {
        let hint = if fifo_watchdog && a.priority.is_none() {
            "; without SCHED_FIFO the default 50 ms link watchdog may trip spuriously: set link.watchdog_ms = 250"
        } else {
            ""
        };
        warn!(event = "realtime", thread = %a.thread, mode = ?a.mode, applied = %a.describe(),
            refused = %a.failed.join("; "),
            "real-time set-up partly refused; running without it{hint}");
    }
}

static NETWORK: OnceLock<Result<Applied, RealtimeError>> = OnceLock::new();

/// The set-up of the network threads of the runtime built by [`runtime`] in
/// this process (the first thread's; all get the same), if one was built.
pub fn network() -> Option<&'static Result<Applied, RealtimeError>> {
    NETWORK.get()
}

/// Why [`runtime`] failed.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// Tokio could not build the runtime.
    #[error("building the tokio runtime: {0}")]
    Build(#[from] std::io::Error),
    /// A network thread's set-up was refused under `"require"`.
    #[error(transparent)]
    Realtime(#[from] RealtimeError),
}

/// The multi-thread tokio runtime of a daemon (and of `teleop demo` and
/// `teleop bench`): `workers` worker threads, each of its threads (workers and
/// blocking pool) set up by [`apply`] with [`RealtimeConfig::for_network`] as
/// it starts, so that the network path is not preempted by ordinary load.
///
/// # Errors
/// [`RuntimeError`]: tokio's, or a refused step under `"require"`.
pub fn runtime(
    cfg: &RealtimeConfig,
    workers: usize,
) -> Result<tokio::runtime::Runtime, RuntimeError> {
    let net = cfg.for_network();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(workers)
        .thread_name("teleop-net")
        .on_thread_start(move || {
            let r = apply(&net, "teleop-net");
            let _ = NETWORK.set(r);
        })
        .enable_all()
        .build()?;
    // A task has run on a worker only after its thread's start hook returned.
    rt.block_on(async { tokio::spawn(async {}).await })
        .map_err(|e| std::io::Error::other(e.to_string()))?;
    match network() {
        Some(Err(e)) => return Err(e.clone().into()),
        Some(Ok(a)) => log(a, false),
        None => {}
    }
    Ok(rt)
}

#[cfg(test)]
mod tests;
