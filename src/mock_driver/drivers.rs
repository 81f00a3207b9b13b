//! [`Drivers`]: two `teleop mock-driver` processes started from this
//! executable for `teleop demo --backend external` and `teleop bench
//! --backend external`, on either transport.

use crate::config::SimConfig;
use anyhow::{Context, Result};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The process ids and shared-memory files of the drivers now running, for
/// a quit that skips the drops ([`kill_running`]).
static RUNNING: Mutex<(Vec<u32>, Vec<PathBuf>)> = Mutex::new((Vec::new(), Vec::new()));

/// Kill every driver [`Drivers`] started that is still running and remove
/// its files: the demo's second Ctrl-C quits with `exit`, which runs no
/// drop.
pub fn kill_running() {
    let Ok(running) = RUNNING.lock() else {
        return;
    };
    for &pid in &running.0 {
        if let Ok(pid) = i32::try_from(pid) {
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(pid),
                nix::sys::signal::Signal::SIGKILL,
            );
        }
    }
    for f in &running.1 {
        let _ = std::fs::remove_file(f);
    }
}

/// Two `teleop mock-driver` processes, one per side, for `teleop demo
/// --backend external` and `teleop bench --backend external`; killed when
/// dropped (and their shared-memory files removed).
pub struct Drivers {
    children: Vec<std::process::Child>,
    files: Vec<PathBuf>,
}

impl Drivers {
    /// Switch both daemons of `cfg` to `external` with driver sockets in
    /// `dir` (or, with `hardware.transport = "shm"`, files in `/dev/shm`
    /// named after `dir`), write the configuration there and start one mock
    /// driver per side (this executable, `teleop mock-driver`); returns once
    /// both drivers' sockets or files exist.
    ///
    /// # Errors
    /// If the configuration cannot be written, a driver cannot be started,
    /// or its socket or file does not appear within 10 s.
    pub fn start(cfg: &mut SimConfig, dir: &std::path::Path) -> Result<Self> {
        Self::start_paced(cfg, dir, false)
    }

    /// [`Drivers::start`], with `paced` drivers on their own clock
    /// ([`crate::mock_driver::MockOptions::paced`]; in shared memory they always are).
    ///
    /// # Errors
    /// As [`Drivers::start`].
    pub fn start_paced(cfg: &mut SimConfig, dir: &std::path::Path, paced: bool) -> Result<Self> {
        cfg.leader_daemon.backend = "external".into();
        cfg.follower_daemon.backend = "external".into();
        cfg.leader_daemon.hardware.driver_socket = dir.join("leader-driver.sock");
        cfg.follower_daemon.hardware.driver_socket = dir.join("follower-driver.sock");
        let shm_dir = default_shm_dir();
        let tag = dir
            .file_name()
            .map_or("teleop".into(), |n| n.to_string_lossy().into_owned());
        cfg.leader_daemon.hardware.shm_file = shm_dir.join(format!("{tag}-leader.shm"));
        cfg.follower_daemon.hardware.shm_file = shm_dir.join(format!("{tag}-follower.shm"));
        // A driver process on a shared host is descheduled now and then as
        // the daemons' own loops are: it gets the stall limit the daemons
        // apply to themselves (`realtime.max_stall_ms`), not the 2 periods
        // meant for a driver on a real-time host.
        let periods = (cfg.max_stall_ms() / cfg.run.period_ms)
            .ceil()
            .clamp(1.0, 100.0) as u32;
        for hw in [
            &mut cfg.leader_daemon.hardware,
            &mut cfg.follower_daemon.hardware,
        ] {
            hw.stall_periods = hw.stall_periods.max(periods);
        }
        eprintln!(
            "driver stall limit {} periods (the daemons' own stall limit, realtime.max_stall_ms; HARDWARE.md §6)",
            cfg.follower_daemon.hardware.stall_periods
        );
        let file = dir.join("drivers.toml");
        std::fs::write(&file, toml::to_string(cfg)?)?;
        let exe = std::env::current_exe().context("this executable")?;
        let ready: Vec<PathBuf> = [&cfg.leader_daemon.hardware, &cfg.follower_daemon.hardware]
            .iter()
            .map(|hw| {
                if hw.transport == "shm" {
                    hw.shm_file.clone()
                } else {
                    hw.driver_socket.clone()
                }
            })
            .collect();
        let mut drivers = Self {
            children: Vec::new(),
            files: Vec::new(),
        };
        for (p, hw) in ready
            .iter()
            .zip([&cfg.leader_daemon.hardware, &cfg.follower_daemon.hardware])
        {
            // An old file would look like a driver that is there already.
            let _ = std::fs::remove_file(p);
            if hw.transport == "shm" {
                drivers.files.push(p.clone());
            }
        }
        for side in ["leader", "follower"] {
            let child = std::process::Command::new(&exe)
                .args(["mock-driver", "--side", side, "--config"])
                .arg(&file)
                .args(paced.then_some("--paced"))
                .stdin(std::process::Stdio::null())
                // Its own process group: a terminal's Ctrl-C goes to the
                // demo, which stops the daemons first and then its drivers.
                .process_group(0)
                .spawn()
                .with_context(|| format!("starting {} mock-driver", exe.display()))?;
            if let Ok(mut r) = RUNNING.lock() {
                r.0.push(child.id());
            }
            drivers.children.push(child);
        }
        if let Ok(mut r) = RUNNING.lock() {
            r.1.extend(drivers.files.iter().cloned());
        }
        let until = Instant::now() + Duration::from_secs(10);
        for p in &ready {
            while !p.exists() {
                if Instant::now() > until {
                    anyhow::bail!("no mock driver at {} after 10 s", p.display());
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        Ok(drivers)
    }
}

/// Where `transport = "shm"` files go by default (`/dev/shm`, else the
/// temporary directory): the directory of a default `shm_file`.
fn default_shm_dir() -> PathBuf {
    teleop_runtime::config::HardwareConfig::default()
        .shm_file
        .parent()
        .map_or_else(std::env::temp_dir, std::path::Path::to_path_buf)
}

impl Drop for Drivers {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        for f in &self.files {
            let _ = std::fs::remove_file(f);
        }
        if let Ok(mut r) = RUNNING.lock() {
            let ids: Vec<u32> = self.children.iter().map(std::process::Child::id).collect();
            r.0.retain(|p| !ids.contains(p));
            r.1.retain(|f| !self.files.contains(f));
        }
    }
}
