//! One process per run directory: `train` (new or `--resume`) holds an exclusive lock on
//! `<run>/lock` while it writes the run, so a second `train`, a `sweep` or a Slurm array task
//! on the same directory is refused instead of interleaving checkpoints. The lock is the
//! kernel's (`flock`), so it is released when the process ends, however it ends (kill -9
//! included): there is no stale lock to clean up.

use std::fs::{File, OpenOptions, TryLockError};
use std::path::{Path, PathBuf};

/// The lock file's name inside a run directory.
pub const LOCK_FILE: &str = "lock";

/// Held while a run directory is being written; dropping it releases the lock.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
    path: PathBuf,
}

impl RunLock {
    /// Locks `<dir>/lock` (creating it); fails at once, saying so, when another process
    /// holds it. `dir` must exist.
    pub fn acquire(dir: &Path) -> anyhow::Result<Self> {
        let path = dir.join(LOCK_FILE);
        let file = open(&path)?;
        match file.try_lock() {
            Ok(()) => Ok(Self { _file: file, path }),
            Err(TryLockError::WouldBlock) => anyhow::bail!(
                "{} is in use by another process (a `train` or `sweep` on it is still running: {} is locked); wait for it to finish, or stop it and `--resume`",
                dir.display(),
                path.display()
            ),
            Err(TryLockError::Error(e)) => {
                anyhow::bail!("cannot lock {}: {e}", path.display())
            }
        }
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Whether another process holds the lock of run directory `dir` now (a run is being
/// trained there). `false` for a directory without a lock file.
pub fn is_locked(dir: &Path) -> anyhow::Result<bool> {
    let path = dir.join(LOCK_FILE);
    if !path.exists() {
        return Ok(false);
    }
    let file = open(&path)?;
    match file.try_lock() {
        Ok(()) => Ok(false), // released when `file` drops
        Err(TryLockError::WouldBlock) => Ok(true),
        Err(TryLockError::Error(e)) => anyhow::bail!("cannot lock {}: {e}", path.display()),
    }
}

fn open(path: &Path) -> anyhow::Result<File> {
    OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .map_err(|e| anyhow::anyhow!("cannot open the run lock {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_until_the_first_lets_go() {
        let dir = tempfile::tempdir().unwrap();
        assert!(!is_locked(dir.path()).unwrap(), "no lock file yet");
        let first = RunLock::acquire(dir.path()).unwrap();
        assert!(is_locked(dir.path()).unwrap());
        let err = RunLock::acquire(dir.path()).unwrap_err().to_string();
        assert!(err.contains("in use by another process"), "{err}");
        drop(first);
        assert!(!is_locked(dir.path()).unwrap());
        RunLock::acquire(dir.path()).unwrap();
    }
}
