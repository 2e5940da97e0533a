//! Host↔device traffic of a backend: submits, blocking readbacks, writes and the bytes each
//! way. The GPU backend counts them ([`crate::engine::Backend::transfers`]); the CPU backend
//! moves nothing and reports zeros. `bench` prints them per SAC update, tests bound them.

/// Counts since the backend was created; subtract two snapshots for one piece of work.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Transfers {
    /// Command buffers submitted.
    pub submits: u64,
    /// Blocking reads of a device buffer to the host (each waits for the queue).
    pub readbacks: u64,
    pub bytes_read: u64,
    /// Host data written to the device: buffer uploads and overwrites.
    pub writes: u64,
    /// Bytes of those writes plus the uniform arena written with each submit.
    pub bytes_written: u64,
}

impl std::ops::Sub for Transfers {
    type Output = Transfers;
    fn sub(self, earlier: Transfers) -> Transfers {
        Transfers {
            submits: self.submits - earlier.submits,
            readbacks: self.readbacks - earlier.readbacks,
            bytes_read: self.bytes_read - earlier.bytes_read,
            writes: self.writes - earlier.writes,
            bytes_written: self.bytes_written - earlier.bytes_written,
        }
    }
}

impl std::fmt::Display for Transfers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} submits, {} readbacks ({} B), {} writes ({} B)",
            self.submits, self.readbacks, self.bytes_read, self.writes, self.bytes_written
        )
    }
}
