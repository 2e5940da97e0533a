//! Safe layer over the MuJoCo C library: model and data with `Drop`, stepping, state access,
//! and the offscreen renderer (`render`, on a headless EGL context: `egl`).
//!
//! Every raw call lives in this module; callers never see a pointer.

mod data;
pub mod egl;
mod model;
pub mod render;
pub mod sys;

pub use data::{Data, SimulationError};
pub use model::{Model, ModelError};

use std::ffi::CStr;
use std::sync::Once;

/// The MuJoCo version the headers were generated from, e.g. `3017000`.
pub const HEADER_VERSION: i64 = sys::mjVERSION_HEADER as i64;

/// The linked library's version string, e.g. `"3.17.0"`.
pub fn library_version_string() -> String {
    // SAFETY: mj_versionString returns a pointer to a static NUL-terminated string.
    unsafe { CStr::from_ptr(sys::mj_versionString()) }
        .to_string_lossy()
        .into_owned()
}

/// Checks once per process that the linked `libmujoco` matches the headers, and routes
/// MuJoCo's warning/error callbacks to `tracing`. Called by `Model` constructors.
pub fn init() -> Result<(), ModelError> {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        // SAFETY: the callback globals are plain function pointers that MuJoCo reads when
        // it reports; we set them once before any model exists.
        unsafe {
            sys::mju_user_warning = Some(on_warning);
            sys::mju_user_error = Some(on_error);
        }
    });
    // SAFETY: mj_version has no preconditions.
    let lib = unsafe { sys::mj_version() } as i64;
    if lib != HEADER_VERSION {
        return Err(ModelError::VersionMismatch {
            library: lib,
            header: HEADER_VERSION,
        });
    }
    Ok(())
}

unsafe extern "C" fn on_warning(msg: *const std::os::raw::c_char) {
    // SAFETY: MuJoCo passes a NUL-terminated message.
    let text = unsafe { CStr::from_ptr(msg) }.to_string_lossy();
    tracing::debug!(target: "mujoco", "{text}");
}

unsafe extern "C" fn on_error(msg: *const std::os::raw::c_char) {
    // SAFETY: MuJoCo passes a NUL-terminated message.
    let text = unsafe { CStr::from_ptr(msg) }.to_string_lossy();
    // MuJoCo's own handler exits the process; unwinding through C is not allowed, so we
    // abort with the message instead of continuing with corrupt state.
    eprintln!("MuJoCo fatal error: {text}");
    std::process::abort();
}
