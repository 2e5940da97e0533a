//! Which build ran a run, on what: `<run>/provenance.jsonl`, one line per start and per
//! resume (the commit of the binary, its build profile, the device with its GEMM and threads,
//! the CPU model), so a table made from run directories can name what made every figure.

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

/// The file, relative to the run directory.
pub const PROVENANCE: &str = "provenance.jsonl";

/// The commit this binary was built from (`build.rs`: `+changes` when its sources differed
/// from the commit, `unknown` outside a git checkout).
pub const BUILD_COMMIT: &str = env!("CONTRAIRL_BUILD_COMMIT");

/// `release` or `debug`.
pub const BUILD_PROFILE: &str = if cfg!(debug_assertions) {
    "debug"
} else {
    "release"
};

/// One segment of a run: the epochs from `first_epoch` on, until the next line's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    pub first_epoch: usize,
    pub commit: String,
    pub profile: String,
    /// The backend's own description, e.g. `cpu (1 thread, faer GEMM)`.
    pub device: String,
    pub threads: usize,
    pub cpu: String,
}

impl Segment {
    /// This process, about to train from `first_epoch` on `device` with `threads` threads.
    pub fn now(first_epoch: usize, device: &str, threads: usize) -> Self {
        Segment {
            first_epoch,
            commit: BUILD_COMMIT.into(),
            profile: BUILD_PROFILE.into(),
            device: device.into(),
            threads,
            cpu: crate::engine::peak::cpu_model(),
        }
    }
}

/// Appends `segment` to the run's file (created when missing).
pub fn append(run: &Path, segment: &Segment) -> anyhow::Result<()> {
    let path = run.join(PROVENANCE);
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(|e| anyhow::anyhow!("cannot open {}: {e}", path.display()))?;
    writeln!(f, "{}", serde_json::to_string(segment)?)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    Ok(())
}

/// The run's segments in order; empty for runs made before the file existed.
pub fn read(run: &Path) -> anyhow::Result<Vec<Segment>> {
    crate::data::read_jsonl(&run.join(PROVENANCE))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_append_in_order_and_a_missing_file_reads_as_none() {
        let dir = tempfile::tempdir().unwrap();
        assert!(read(dir.path()).unwrap().is_empty());
        let a = Segment::now(1, "cpu (1 thread, faer GEMM)", 1);
        let b = Segment::now(7, "cpu (2 threads, faer GEMM)", 2);
        append(dir.path(), &a).unwrap();
        append(dir.path(), &b).unwrap();
        assert_eq!(read(dir.path()).unwrap(), vec![a.clone(), b]);
        assert_eq!(a.commit, BUILD_COMMIT);
        assert!(!a.commit.is_empty() && !a.cpu.is_empty());
    }

    #[test]
    fn a_damaged_line_is_an_error_naming_the_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(PROVENANCE), "{\"first_epoch\": 1}\n").unwrap();
        let e = read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("provenance.jsonl, line 1"), "{e}");
    }
}
