//! Data on disk: `.npz` I/O, expert demonstration sets, Gymnasium reference rollouts,
//! checkpoints. Depends on `envs` (contexts, the env to replay in); `envs` knows nothing of files.

pub mod checkpoint;
pub mod demos;
pub mod npz;
pub mod reference;
