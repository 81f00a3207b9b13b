//! [`Scratch`]: the demos' private temporary directory and their watch on
//! Ctrl-C and SIGTERM.

use anyhow::{bail, Context, Result};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicI32, Ordering};
use std::sync::Arc;

/// A demo's private temporary directory (mode 0700, this user's: the
/// throwaway private keys and the operator token live there), removed on
/// drop, and its watch on Ctrl-C and SIGTERM: the first asks for the
/// graceful stop (the run ends, the daemons stop, the report of what was
/// run is printed, the directory removed, and the command exits with
/// 128 + the signal's number); a second kills the mock drivers of
/// `--backend external`, removes the directory and quits at once.
pub struct Scratch {
    /// The directory.
    pub dir: PathBuf,
    /// The signal that asked for the stop (`SIGINT` or `SIGTERM`), 0 for none.
    signal: Arc<AtomicI32>,
    watcher: tokio::task::JoinHandle<()>,
}

impl Scratch {
    /// `$TMPDIR/{prefix}-{pid}`, created, and the watch started.
    ///
    /// # Errors
    /// If the directory cannot be made, or one of that name is not this
    /// user's own (a symbolic link, another owner).
    pub fn new(prefix: &str) -> Result<Self> {
        use tokio::signal::unix::{signal, SignalKind};
        let dir = std::env::temp_dir().join(format!("{prefix}-{}", std::process::id()));
        private_dir(&dir)?;
        let signal_seen = Arc::new(AtomicI32::new(0));
        let (set, gone) = (signal_seen.clone(), dir.clone());
        let watcher = tokio::spawn(async move {
            let mut term = signal(SignalKind::terminate()).ok();
            loop {
                let (why, number) = tokio::select! {
                    _ = tokio::signal::ctrl_c() => ("Ctrl-C", nix::libc::SIGINT),
                    () = async {
                        match term.as_mut() {
                            Some(t) => {
                                t.recv().await;
                            }
                            None => std::future::pending::<()>().await,
                        }
                    } => ("SIGTERM", nix::libc::SIGTERM),
                };
                if set.swap(number, Ordering::SeqCst) == 0 {
                    eprintln!("\n{why}: stopping gracefully (once more to quit at once)");
                } else {
                    crate::mock_driver::kill_running();
                    let _ = std::fs::remove_dir_all(&gone);
                    eprintln!("{why} again: quitting without the report");
                    std::process::exit(128 + number);
                }
            }
        });
        Ok(Self {
            dir,
            signal: signal_seen,
            watcher,
        })
    }

    /// Whether Ctrl-C or SIGTERM asked for the stop.
    pub fn interrupted(&self) -> bool {
        self.signal.load(Ordering::SeqCst) != 0
    }

    /// The signal's number that asked for the stop, if any.
    pub fn signal(&self) -> Option<i32> {
        Some(self.signal.load(Ordering::SeqCst)).filter(|&n| n != 0)
    }
}

/// Make `dir` with mode 0700, or take one of that name (a demo of the same
/// process id that died) only if it is a directory of this user's, not a
/// link; its mode is then set to 0700.
fn private_dir(dir: &Path) -> Result<()> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => return Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(e).with_context(|| format!("creating {}", dir.display())),
    }
    let m = std::fs::symlink_metadata(dir).with_context(|| format!("reading {}", dir.display()))?;
    if !m.file_type().is_dir() || m.uid() != nix::unistd::getuid().as_raw() {
        bail!(
            "{} exists and is not a directory of this user's: remove it, or set TMPDIR elsewhere",
            dir.display()
        );
    }
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
        .with_context(|| format!("setting {} to mode 0700", dir.display()))
}

impl Drop for Scratch {
    fn drop(&mut self) {
        self.watcher.abort();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
