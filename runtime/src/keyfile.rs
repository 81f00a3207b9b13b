//! Pre-shared key files: 32 random bytes as 64 hex digits and a newline,
//! readable by the owner only. The helpers that create and read such owner-only
//! files are shared with the operator tokens of [`crate::token`].

use std::io::Write;
use std::path::Path;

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
    /// Not 64 hex digits.
    #[error("{path}: not a teleop key (expected 64 hex digits, as written by `teleop keygen`)")]
    Format {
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
    let meta = std::fs::metadata(path).map_err(io(path))?;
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
    let _ = meta;
    std::fs::read_to_string(path).map_err(io(path))
}

/// Write a fresh random key to `path` with mode 0600; never overwrites.
///
/// # Errors
/// [`KeyFileError`] if the file exists or cannot be written.
pub fn generate(path: &Path) -> Result<(), KeyFileError> {
    let key: [u8; 32] = rand::random();
    let hex: String = key.iter().map(|b| format!("{b:02x}")).collect();
    write_private(path, &hex)
}

/// Read a key, refusing files that group or others can access.
///
/// # Errors
/// [`KeyFileError`] naming the file and how to fix it.
pub fn load(path: &Path) -> Result<[u8; 32], KeyFileError> {
    let text = read_private(path)?;
    let hex = text.trim();
    let format = || KeyFileError::Format {
        path: path.display().to_string(),
    };
    if hex.len() != 64 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format());
    }
    let mut key = [0u8; 32];
    for (i, k) in key.iter_mut().enumerate() {
        *k = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|_| format())?;
    }
    Ok(key)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generate_load_and_refuse_open_permissions() {
        let dir = std::env::temp_dir().join(format!("teleop-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("k");
        let _ = std::fs::remove_file(&p);
        generate(&p).unwrap();
        let k = load(&p).unwrap();
        assert_ne!(k, [0; 32]);
        assert!(matches!(generate(&p), Err(KeyFileError::Exists { .. })));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
            let e = load(&p).unwrap_err();
            assert!(e.to_string().contains("chmod 600"), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
