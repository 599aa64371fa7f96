//! The two file rules every part of shoal follows, in one place:
//!
//! - **Writes are atomic and durable**: a temporary file beside the target,
//!   written and synced, renamed over it, then the directory synced, so a
//!   crash or a power cut leaves the old file or the new one, never half of
//!   one (the missions journal, the twin's checkpoints, the fleet file).
//! - **Secrets are private**: a file that holds keys or tokens is written
//!   0600 whatever the umask, and one that group or others can read is refused
//!   with its path, its mode and the `chmod` that fixes it (the fleet file, a
//!   key file, a config with tokens, the TLS key).
//!
//! The only I/O in shoal-proto: these files are part of the contract (the
//! fleet file is written by `shoal fleet`, `shoal sim` and `shoal up` and read
//! by the bridge).

use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Who may read a file written by [`write_atomically`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// 0600: it holds secrets.
    Private,
    /// 0644 (less the umask).
    Shared,
}

/// Replace `path` with `bytes` atomically and durably (see the module doc).
pub fn write_atomically(path: &Path, bytes: &[u8], access: Access) -> std::io::Result<()> {
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".tmp");
    let tmp = path.with_file_name(tmp_name);
    // A temporary file left by a crash is ours to replace; create_new then
    // guarantees the mode below is the one the file was created with.
    let _ = std::fs::remove_file(&tmp);
    let mode = match access {
        Access::Private => 0o600,
        Access::Shared => 0o644,
    };
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .open(&tmp)?;
    if access == Access::Private {
        // mode() is filtered by the umask; make sure of 0600 whatever it is.
        f.set_permissions(std::fs::Permissions::from_mode(0o600))?;
    }
    f.write_all(bytes)?;
    f.sync_all()?;
    drop(f);
    std::fs::rename(&tmp, path)?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::File::open(dir)?.sync_all()
}

/// A secret file that cannot be read, or that others can.
#[derive(Debug, thiserror::Error)]
pub enum SecretFileError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{path} holds secrets but others can read it (mode {mode:04o}); run `chmod 600 {path}`"
    )]
    Exposed { path: PathBuf, mode: u32 },
}

/// Refuse `path` if group or others can read or write it.
pub fn check_private(path: &Path) -> Result<(), SecretFileError> {
    let meta = std::fs::metadata(path).map_err(|source| SecretFileError::Read {
        path: path.into(),
        source,
    })?;
    let mode = meta.permissions().mode() & 0o777;
    if mode & 0o077 != 0 {
        return Err(SecretFileError::Exposed {
            path: path.into(),
            mode,
        });
    }
    Ok(())
}

/// The text of a secret file, refusing one that group or others can read.
pub fn read_secret(path: &Path) -> Result<String, SecretFileError> {
    check_private(path)?;
    std::fs::read_to_string(path).map_err(|source| SecretFileError::Read {
        path: path.into(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_private_write_is_0600_whole_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fleet.toml");
        std::fs::write(&path, "old").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        // A temporary left by a crash, world-readable.
        std::fs::write(dir.path().join("fleet.toml.tmp"), "half").unwrap();
        write_atomically(&path, b"new", Access::Private).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("fleet.toml")]);
        assert_eq!(read_secret(&path).unwrap(), "new");
    }

    #[test]
    fn an_exposed_secret_is_refused_with_its_mode_and_the_fix() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("key.hex");
        write_atomically(&path, b"00", Access::Shared).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o640)).unwrap();
        let e = read_secret(&path).unwrap_err().to_string();
        assert!(
            e.contains("mode 0640") && e.contains("chmod 600") && e.contains("key.hex"),
            "{e}"
        );
        let e = read_secret(&dir.path().join("none"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot read") && e.contains("none"), "{e}");
    }
}
