//! Static key files of the Noise channel, managed like SSH's (`PROTOCOL.md` §6).
//!
//! `teleop keygen --identity NAME FILE` writes `FILE` (mode 0600, never
//! overwritten) holding comment lines (`#`) and one line
//! `x25519-private:` + 64 hex digits, and `FILE.pub` (mode 0644) holding
//! `x25519:` + 64 hex digits, a space and the identity. The public key goes
//! into the peer's configuration: the leader lists each follower's under
//! `[leader_daemon.followers]`, the follower pins the leader's as
//! `follower_daemon.leader_public_key`. The helpers that create and read such
//! owner-only files are shared with the operator tokens of [`crate::token`].

use std::io::Write;
use std::path::{Path, PathBuf};
use teleop_protocol::keys::{PrivateKey, PublicKey, PRIVATE_PREFIX};

/// Why a key file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum KeyFileError {
    /// I/O error.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The file is readable by group or others.
    #[error("{path}: secret file is accessible by group or others (mode {mode:03o}); run `chmod 600 {path}`")]
    Permissions {
        /// File.
        path: String,
        /// Its permission bits.
        mode: u32,
    },
    /// Not a private key file.
    #[error("{path}: not a teleop private key (expected one line `x25519-private:` and 64 hex digits, as written by `teleop keygen --identity NAME FILE`)")]
    Format {
        /// File.
        path: String,
    },
    /// A pre-shared key of protocol version 2.
    #[error("{path}: a pre-shared link key of protocol version 2; the link now uses a key pair per identity: create one with `teleop keygen --identity NAME FILE` on each host and exchange the public keys (README, \"Running the daemons on two hosts\")")]
    OldSharedKey {
        /// File.
        path: String,
    },
    /// Not an operator token.
    #[error("{path}: not a teleop operator token (expected `teleop-op-` and 64 hex digits on one line, as written by `teleop keygen --operator`)")]
    TokenFormat {
        /// File.
        path: String,
    },
    /// Refusing to overwrite.
    #[error("{path}: exists; remove it first if you mean to replace it")]
    Exists {
        /// File.
        path: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> KeyFileError + '_ {
    move |source| KeyFileError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Create `path` for writing with mode 0600; never overwrites.
///
/// # Errors
/// [`KeyFileError::Exists`] if the file exists, [`KeyFileError::Io`] otherwise.
pub(crate) fn create_private(path: &Path) -> Result<std::fs::File, KeyFileError> {
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true).create_new(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut opts, 0o600);
    opts.open(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AlreadyExists {
            KeyFileError::Exists {
                path: path.display().to_string(),
            }
        } else {
            io(path)(e)
        }
    })
}

/// Write `line` and a newline to a new owner-only file (see [`create_private`]).
///
/// # Errors
/// [`KeyFileError`] if the file exists or cannot be written.
pub(crate) fn write_private(path: &Path, line: &str) -> Result<(), KeyFileError> {
    let mut f = create_private(path)?;
    writeln!(f, "{line}").map_err(io(path))
}

/// Read a whole file, refusing one that group or others can access.
///
/// # Errors
/// [`KeyFileError::Permissions`] with the `chmod` to fix it, or [`KeyFileError::Io`].
pub(crate) fn read_private(path: &Path) -> Result<String, KeyFileError> {
    use std::io::Read;
    // The mode of the file opened, not of the path before opening it.
    let mut f = std::fs::File::open(path).map_err(io(path))?;
    let meta = f.metadata().map_err(io(path))?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = meta.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            return Err(KeyFileError::Permissions {
                path: path.display().to_string(),
                mode,
            });
        }
    }
    // Sized from the start, so no reallocation leaves a copy of the key
    // behind in freed memory (the caller wipes this one).
    let mut text = String::with_capacity(meta.len() as usize + 1);
    f.read_to_string(&mut text).map_err(io(path))?;
    Ok(text)
}

/// Where the public key of the private key file `path` is written: `path.pub`.
pub fn public_path(path: &Path) -> PathBuf {
    let mut p = path.as_os_str().to_owned();
    p.push(".pub");
    PathBuf::from(p)
}

/// Write a fresh key pair for `identity`: the private key to `path` (mode
/// 0600), the public key to `path.pub`; returns the public key. Never
/// overwrites either file.
///
/// # Errors
/// [`KeyFileError`] if a file exists or cannot be written.
pub fn generate(path: &Path, identity: &str) -> Result<PublicKey, KeyFileError> {
    let key = PrivateKey::from_bytes(rand::random());
    let public = key.public();
    let pub_path = public_path(path);
    if pub_path.exists() {
        return Err(KeyFileError::Exists {
            path: pub_path.display().to_string(),
        });
    }
    let text = zeroize::Zeroizing::new(format!(
        "# teleop private key of identity {identity:?} (Noise static key, X25519). Keep it secret: mode 0600.\n# public key: {public}\n{}",
        key.to_text().as_str()
    ));
    write_private(path, &text)?;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        // §6's 0644, whatever the umask adds (a umask only takes bits away).
        options.mode(0o644);
    }
    let mut f = options.open(&pub_path).map_err(io(&pub_path))?;
    writeln!(f, "{public} {identity}").map_err(io(&pub_path))?;
    Ok(public)
}

/// The lines of a key file that are not comments (`PROTOCOL.md` §6): lines
/// end in LF or CR LF; spaces and tabs at either end of a line are ignored;
/// a line that is then empty or starts with `#` is a comment.
fn key_lines(text: &str) -> Vec<&str> {
    // A CR ends a line only before an LF: a last line that ends in a lone
    // CR keeps it, and is then not a key.
    text.split_inclusive('\n')
        .map(|l| match l.strip_suffix('\n') {
            Some(l) => l.strip_suffix('\r').unwrap_or(l),
            None => l,
        })
        .map(|l| l.trim_matches([' ', '\t']))
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .collect()
}

/// Read a private key, refusing files that group or others can access.
///
/// # Errors
/// [`KeyFileError`] naming the file and how to fix it.
pub fn load(path: &Path) -> Result<PrivateKey, KeyFileError> {
    let text = zeroize::Zeroizing::new(read_private(path)?);
    let lines = key_lines(&text);
    let p = || path.display().to_string();
    match lines[..] {
        [line] if line.starts_with(PRIVATE_PREFIX) => {
            PrivateKey::parse(line).ok_or(KeyFileError::Format { path: p() })
        }
        [line] if line.len() == 64 && line.bytes().all(|b| b.is_ascii_hexdigit()) => {
            Err(KeyFileError::OldSharedKey { path: p() })
        }
        _ => Err(KeyFileError::Format { path: p() }),
    }
}

/// Fresh throwaway key pairs for the leader and the follower of `cfg`, in
/// `dir` (replacing what an earlier run left there), and `cfg` set to use
/// them in keyed mode: how `teleop demo` and `teleop bench` run out of the box.
///
/// # Errors
/// [`KeyFileError`] if a file cannot be written.
pub fn throwaway_pair(cfg: &mut crate::config::SimConfig, dir: &Path) -> Result<(), KeyFileError> {
    let identity = cfg.follower_daemon.identity.clone();
    let key = |name: &str| {
        let path = dir.join(format!("{name}.key"));
        for p in [&path, &public_path(&path)] {
            if p.exists() {
                std::fs::remove_file(p).map_err(io(p))?;
            }
        }
        generate(&path, name).map(|public| (path, public))
    };
    let (leader_path, leader_public) = key("leader")?;
    let (follower_path, follower_public) = key(&identity)?;
    cfg.link.auth = crate::config::AuthConfig::Keyed;
    cfg.leader_daemon.private_key_file = Some(leader_path);
    cfg.leader_daemon.followers = [(identity, follower_public.to_string())].into();
    cfg.follower_daemon.private_key_file = Some(follower_path);
    cfg.follower_daemon.leader_public_key = Some(leader_public.to_string());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_lines_follow_the_documented_format() {
        let k = format!("x25519-private:{}", "ab".repeat(32));
        let crlf = format!("# comment\r\n\r\n \t{k}\t \r\n  # indented comment\r\n");
        assert_eq!(key_lines(&crlf), vec![k.as_str()]);
        assert_eq!(key_lines(&k), vec![k.as_str()], "no final LF");
        // a lone CR is not a line end: it stays in the line, which is then no key
        assert_eq!(key_lines(&format!("{k}\r# x")).len(), 1);
        assert!(PrivateKey::parse(key_lines(&format!("{k}\r# x"))[0]).is_none());
        // nor at the end of the file
        assert_eq!(key_lines(&format!("{k}\r")), vec![format!("{k}\r")]);
        assert!(PrivateKey::parse(&format!("{k}\r")).is_none());
    }

    #[test]
    fn generate_load_and_refuse_open_permissions_and_old_keys() {
        let dir = std::env::temp_dir().join(format!("teleop-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("k");
        let _ = std::fs::remove_file(&p);
        let _ = std::fs::remove_file(public_path(&p));
        let public = generate(&p, "follower-1").unwrap();
        let k = load(&p).unwrap();
        assert_eq!(k.public(), public);
        let pub_text = std::fs::read_to_string(public_path(&p)).unwrap();
        assert_eq!(pub_text, format!("{public} follower-1\n"));
        assert_eq!(
            PublicKey::parse(pub_text.split_whitespace().next().unwrap()),
            Some(public)
        );
        assert!(matches!(
            generate(&p, "x"),
            Err(KeyFileError::Exists { .. })
        ));
        let old = dir.join("old");
        let _ = std::fs::remove_file(&old);
        write_private(&old, &"ab".repeat(32)).unwrap();
        assert!(matches!(load(&old), Err(KeyFileError::OldSharedKey { .. })));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600);
            // 0644 at most, whatever the umask: never group- or world-writable.
            let public_mode = std::fs::metadata(public_path(&p))
                .unwrap()
                .permissions()
                .mode();
            assert_eq!(public_mode & 0o777 & !0o644, 0, "{public_mode:o}");
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
            let e = load(&p).unwrap_err();
            assert!(e.to_string().contains("chmod 600"), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
