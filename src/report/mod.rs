//! Figures for people: PNG heat maps drawn with `plotters` and an embedded font.
//!
//! - [`heatmap`]: labelled matrices (rows × columns) with a colour bar, stacked in panels.

pub mod heatmap;
