//! Data on disk: `.npz` I/O, expert demonstration sets.

pub mod checkpoint;
pub mod demos;
pub mod npz;
