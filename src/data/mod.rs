//! Data on disk: `.npz` I/O, expert demonstration sets, Gymnasium reference rollouts,
//! checkpoints, and the resident memory a checkpoint write takes. Depends on `envs` (contexts, the env to replay in); `envs` knows nothing of files.

pub mod checkpoint;
pub mod demos;
pub mod npz;
pub mod peak_memory;
pub mod reference;
pub mod tfevents;

pub use checkpoint::write_durably;

/// Writes `bytes` to `path` through `<path>.partial` and a rename, durably
/// ([`write_durably`]), with the path in the error.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    write_durably(path, bytes).map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))
}

/// The records of a JSON-lines file in order, blank lines skipped; a missing file has none,
/// and a malformed line is an error naming the file and the line.
pub fn read_jsonl<T: serde::de::DeserializeOwned>(
    path: &std::path::Path,
) -> anyhow::Result<Vec<T>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => anyhow::bail!("cannot read {}: {e}", path.display()),
    };
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map_err(|e| anyhow::anyhow!("{}, line {}: {e}", path.display(), i + 1))
        })
        .collect()
}
