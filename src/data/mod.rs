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
