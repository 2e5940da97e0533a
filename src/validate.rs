//! Range checks of config values, shared by every config section: a key's value must be
//! finite and inside its interval, and the message names the key and the interval.

/// One end of an allowed interval.
#[derive(Clone, Copy)]
pub enum Bound {
    Open(f64),
    Closed(f64),
}
pub use Bound::{Closed, Open};

/// `key = v` must be finite and within `(lo, hi)` / `[lo, hi]` as the bounds say.
pub fn in_range(key: &str, v: f64, lo: Bound, hi: Bound) -> anyhow::Result<()> {
    let above = match lo {
        Open(l) => v > l,
        Closed(l) => v >= l,
    };
    let below = match hi {
        Open(h) => v < h,
        Closed(h) => v <= h,
    };
    if v.is_finite() && above && below {
        return Ok(());
    }
    let (l, lb) = match lo {
        Open(l) => (l, '('),
        Closed(l) => (l, '['),
    };
    let (h, hb) = match hi {
        Open(h) => (h, ')'),
        Closed(h) => (h, ']'),
    };
    anyhow::bail!("{key} = {v} must be a finite number in {lb}{l}, {h}{hb}")
}
