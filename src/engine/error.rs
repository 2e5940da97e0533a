//! Errors of the compute engine: shape mismatches, device selection and device failures.

/// Everything that can go wrong in the engine. Shape errors name what was given and what
/// was expected; device errors name what was asked for and what exists.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// A buffer handed to a kernel has the wrong length.
    #[error("{kernel}: buffer `{what}` has {given} elements, expected {expected} ({shape})")]
    Shape {
        kernel: &'static str,
        what: &'static str,
        given: usize,
        expected: usize,
        /// The shape the kernel derived the expectation from, e.g. `(M=2, B=7, in=3)`.
        shape: String,
    },
    /// A kernel parameter is outside the range the kernel supports.
    #[error("{kernel}: invalid argument: {message}")]
    Invalid {
        kernel: &'static str,
        message: String,
    },
    /// `--device` named something that is not a device kind.
    #[error("unknown device `{given}`; valid values are: auto, gpu, software, cpu")]
    UnknownDevice { given: String },
    /// The requested kind of adapter does not exist on this machine.
    #[error("no {requested} adapter found; adapters present: {found}")]
    NoAdapter {
        requested: &'static str,
        found: String,
    },
    /// wgpu failed to create a device on the chosen adapter.
    #[error("could not open device on adapter `{adapter}`: {message}")]
    DeviceCreation { adapter: String, message: String },
    /// The device did not finish the submitted work within the timeout.
    #[error("device `{adapter}` did not finish within {seconds:.1} s (timeout)")]
    Timeout { adapter: String, seconds: f64 },
    /// wgpu reported a validation or out-of-memory error, or a mapping failed.
    #[error("device error on `{adapter}`: {message}")]
    Device { adapter: String, message: String },
}

/// Result type of the engine.
pub type Result<T> = std::result::Result<T, EngineError>;

/// Checks that `given == expected`, else returns [`EngineError::Shape`].
pub fn check_len(
    kernel: &'static str,
    what: &'static str,
    given: usize,
    expected: usize,
    shape: impl FnOnce() -> String,
) -> Result<()> {
    shape_error_unless(given == expected, kernel, what, given, expected, shape)
}

/// Checks that `given >= expected` (a buffer at least this long), else a shape error.
pub fn check_min_len(
    kernel: &'static str,
    what: &'static str,
    given: usize,
    expected: usize,
    shape: impl FnOnce() -> String,
) -> Result<()> {
    shape_error_unless(given >= expected, kernel, what, given, expected, shape)
}

/// `Ok` when `ok`, else the [`EngineError::Shape`] of these values.
fn shape_error_unless(
    ok: bool,
    kernel: &'static str,
    what: &'static str,
    given: usize,
    expected: usize,
    shape: impl FnOnce() -> String,
) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(EngineError::Shape {
            kernel,
            what,
            given,
            expected,
            shape: shape(),
        })
    }
}
