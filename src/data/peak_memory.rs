//! The process's resident memory and its peak, from Linux's `/proc/self`: how much memory
//! a checkpoint write takes on top of what the process already holds (`bench checkpoint`,
//! `tests/checkpoint_memory.rs`).

use anyhow::Context;

/// `VmRSS` (now) and `VmHWM` (peak since start or the last [`reset_peak`]), in bytes.
#[derive(Clone, Copy, Debug)]
pub struct Resident {
    pub now: u64,
    pub peak: u64,
}

/// Reads `/proc/self/status`.
pub fn resident() -> anyhow::Result<Resident> {
    let status =
        std::fs::read_to_string("/proc/self/status").context("reading /proc/self/status")?;
    let field = |key: &str| -> anyhow::Result<u64> {
        let line = status
            .lines()
            .find(|l| l.starts_with(key))
            .with_context(|| format!("/proc/self/status has no {key}"))?;
        let kb: u64 = line[key.len()..]
            .trim()
            .trim_end_matches("kB")
            .trim()
            .parse()
            .with_context(|| format!("/proc/self/status: malformed `{line}`"))?;
        Ok(kb * 1024)
    };
    Ok(Resident {
        now: field("VmRSS:")?,
        peak: field("VmHWM:")?,
    })
}

/// Resets the peak to the current resident size (writes `5` to `/proc/self/clear_refs`).
pub fn reset_peak() -> anyhow::Result<()> {
    std::fs::write("/proc/self/clear_refs", "5")
        .context("resetting the peak resident size (/proc/self/clear_refs)")
}

/// Runs `f` and returns its result with the resident memory it added at its peak, in bytes
/// (the peak during `f` minus the resident size just before it).
pub fn transient<T>(f: impl FnOnce() -> T) -> anyhow::Result<(T, u64)> {
    reset_peak()?;
    let before = resident()?.now;
    let out = f();
    let peak = resident()?.peak;
    Ok((out, peak.saturating_sub(before)))
}
