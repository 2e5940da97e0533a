//! The embedded font of every figure: DejaVu Sans (`assets/fonts/`, Bitstream Vera licence),
//! registered once with plotters' `ab_glyph` renderer, so figures render the same on a bare
//! machine without system fonts or fontconfig.

use std::sync::OnceLock;

use anyhow::anyhow;
use plotters::prelude::*;
use plotters::style::{register_font, FontDesc, FontStyle};

/// Family name the embedded font is registered under.
const FAMILY: &str = "DejaVu Sans";
const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Registers the embedded font once (plotters keeps a process-wide font table).
pub fn ensure_font() -> anyhow::Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    anyhow::ensure!(
        ok,
        "the embedded font assets/fonts/DejaVuSans.ttf does not parse"
    );
    Ok(())
}

/// The embedded font at `size` pixels.
pub fn font(size: f64) -> FontDesc<'static> {
    FontDesc::new(FontFamily::Name(FAMILY), size, FontStyle::Normal)
}

/// Width in pixels of `text` at `size`.
pub fn text_width(text: &str, size: f64) -> anyhow::Result<i32> {
    let (w, _) = font(size)
        .box_size(text)
        .map_err(|e| anyhow!("cannot lay out text `{text}`: {e:?}"))?;
    Ok(w as i32)
}
