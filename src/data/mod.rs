//! Data on disk: `.npz` I/O, expert demonstration sets, Gymnasium reference rollouts,
//! checkpoints, and the resident memory a checkpoint write takes. Depends on `envs` (contexts, the env to replay in); `envs` knows nothing of files.

pub mod checkpoint;
pub mod demos;
pub mod npz;
pub mod peak_memory;
pub mod reference;
