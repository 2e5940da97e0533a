//! Labelled heat maps as PNG: one or more panels (rows × columns of values) stacked
//! vertically, one shared viridis colour scale with a colour bar beside each panel, the value
//! printed in every cell, and optional framed cells (e.g. the winner of a row).
//!
//! Text is drawn with the embedded font ([`super::font`]).

use std::path::Path;

use anyhow::anyhow;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::font::{ensure_font, font, text_width};

const PAD: i32 = 12;
const TITLE_H: i32 = 30;
const CELL_H: i32 = 30;
const MIN_CELL_W: i32 = 64;
const LABEL_H: i32 = 22;
const BAR_GAP: i32 = 14;
const BAR_W: i32 = 18;
const BAR_LABEL_W: i32 = 70;
const TEXT: f64 = 13.0;
const TITLE: f64 = 15.0;
/// Cells without data.
const NO_DATA: RGBColor = RGBColor(215, 215, 215);

/// One panel: `values` is `(rows, cols)` row-major; NaN marks a cell without data.
#[derive(Clone, Debug)]
pub struct Heatmap {
    pub title: String,
    /// Row labels `(rows,)`, drawn left of the grid.
    pub rows: Vec<String>,
    /// Column labels `(cols,)`, drawn under the grid.
    pub cols: Vec<String>,
    /// Caption under the column labels (what the columns are).
    pub x_label: String,
    pub values: Vec<f64>,
    /// `(row, col)` cells drawn with a red frame.
    pub marked: Vec<(usize, usize)>,
}

impl Heatmap {
    fn check(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            !self.rows.is_empty() && !self.cols.is_empty(),
            "heat map `{}` has no cells",
            self.title
        );
        anyhow::ensure!(
            self.values.len() == self.rows.len() * self.cols.len(),
            "heat map `{}`: {} values for {} × {} cells",
            self.title,
            self.values.len(),
            self.rows.len(),
            self.cols.len()
        );
        Ok(())
    }

    fn value(&self, r: usize, c: usize) -> f64 {
        self.values[r * self.cols.len() + c]
    }
}

/// The finite range of all values, widened when flat so the scale stays defined.
pub fn value_range(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return None;
    }
    let pad = if hi - lo < 1e-9 { 1e-3 } else { 0.0 };
    Some((lo - pad, hi + pad))
}

fn colour(v: f64, (lo, hi): (f64, f64)) -> RGBColor {
    if v.is_finite() {
        ViridisRGB.get_color_normalized(v as f32, lo as f32, hi as f32)
    } else {
        NO_DATA
    }
}

/// Black on light colours, white on dark ones.
fn ink(c: RGBColor) -> RGBColor {
    let luma = 0.299 * c.0 as f64 + 0.587 * c.1 as f64 + 0.114 * c.2 as f64;
    if luma > 128.0 {
        BLACK
    } else {
        WHITE
    }
}

/// Width in pixels of the widest of `labels` at `size`.
fn widest<'a>(mut labels: impl Iterator<Item = &'a String>, size: f64) -> anyhow::Result<i32> {
    labels.try_fold(0, |w, l| Ok(w.max(text_width(l, size)?)))
}

/// Pixel sizes shared by every panel of a figure.
struct Layout {
    left: i32,
    cell_w: i32,
    cols: usize,
    /// The widest title, which may be wider than a narrow grid.
    title_w: i32,
    panel_h: Vec<i32>,
}

impl Layout {
    fn new(panels: &[Heatmap]) -> anyhow::Result<Self> {
        let left = widest(panels.iter().flat_map(|p| &p.rows), TEXT)? + 2 * PAD;
        let col_label = widest(panels.iter().flat_map(|p| &p.cols), TEXT)?;
        let cols = panels.iter().map(|p| p.cols.len()).max().unwrap_or(1);
        Ok(Layout {
            left,
            cell_w: MIN_CELL_W.max(col_label + 10),
            cols,
            title_w: widest(panels.iter().map(|p| &p.title), TITLE)?,
            panel_h: panels
                .iter()
                .map(|p| TITLE_H + p.rows.len() as i32 * CELL_H + 2 * LABEL_H + PAD)
                .collect(),
        })
    }

    fn size(&self) -> (u32, u32) {
        let grid = self.left + self.cols as i32 * self.cell_w + BAR_GAP + BAR_W + BAR_LABEL_W;
        let w = grid.max(PAD + self.title_w) + PAD;
        let h = self.panel_h.iter().sum::<i32>() + PAD;
        (w as u32, h as u32)
    }
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;
/// Top-left and bottom-right pixel of a rectangle.
type Corners = ((i32, i32), (i32, i32));

fn draw_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing the heat map failed: {e:?}")
}

fn label(area: &Area, text: &str, at: (i32, i32), size: f64, pos: Pos) -> anyhow::Result<()> {
    let style = TextStyle::from(font(size)).pos(pos).color(&BLACK);
    area.draw(&Text::new(text.to_string(), at, style))
        .map_err(draw_err)
}

/// One cell `[a, b]`: filled with the colour of `v`, `v` printed in a readable ink.
fn draw_cell(area: &Area, (a, b): Corners, v: f64, range: (f64, f64)) -> anyhow::Result<()> {
    let fill = colour(v, range);
    area.draw(&Rectangle::new([a, b], fill.filled()))
        .map_err(draw_err)?;
    let text = if v.is_finite() {
        format!("{v:+.3}")
    } else {
        "n/a".into()
    };
    let ink = ink(fill);
    let centre = Pos::new(HPos::Center, VPos::Center);
    let style = TextStyle::from(font(TEXT - 1.0)).pos(centre).color(&ink);
    let mid = ((a.0 + b.0) / 2, (a.1 + b.1) / 2);
    area.draw(&Text::new(text, mid, style)).map_err(draw_err)
}

/// Draws `p` with its top edge at `top`; the grid's cells, labels and colour bar.
fn draw_panel(
    area: &Area,
    l: &Layout,
    p: &Heatmap,
    top: i32,
    range: (f64, f64),
) -> anyhow::Result<()> {
    let centre = Pos::new(HPos::Center, VPos::Center);
    label(
        area,
        &p.title,
        (PAD, top + TITLE_H / 2),
        TITLE,
        Pos::new(HPos::Left, VPos::Center),
    )?;
    let grid_top = top + TITLE_H;
    let cell = |r: usize, c: usize| {
        let (x, y) = (l.left + c as i32 * l.cell_w, grid_top + r as i32 * CELL_H);
        ((x, y), (x + l.cell_w, y + CELL_H))
    };
    for (r, row) in p.rows.iter().enumerate() {
        let right = Pos::new(HPos::Right, VPos::Center);
        label(
            area,
            row,
            (l.left - 8, grid_top + r as i32 * CELL_H + CELL_H / 2),
            TEXT,
            right,
        )?;
        for c in 0..p.cols.len() {
            draw_cell(area, cell(r, c), p.value(r, c), range)?;
        }
    }
    for &(r, c) in &p.marked {
        let (a, b) = cell(r, c);
        let frame = RED.stroke_width(3);
        area.draw(&Rectangle::new(
            [(a.0 + 1, a.1 + 1), (b.0 - 2, b.1 - 2)],
            frame,
        ))
        .map_err(draw_err)?;
    }
    let grid_bottom = grid_top + p.rows.len() as i32 * CELL_H;
    for (c, col) in p.cols.iter().enumerate() {
        let x = l.left + c as i32 * l.cell_w + l.cell_w / 2;
        label(area, col, (x, grid_bottom + LABEL_H / 2 + 2), TEXT, centre)?;
    }
    let grid_mid = l.left + p.cols.len() as i32 * l.cell_w / 2;
    label(
        area,
        &p.x_label,
        (grid_mid, grid_bottom + LABEL_H + LABEL_H / 2 + 2),
        TEXT,
        centre,
    )?;
    let bar_x = l.left + l.cols as i32 * l.cell_w + BAR_GAP;
    draw_bar(area, (bar_x, grid_top), grid_bottom - grid_top, range)
}

/// A vertical colour bar `height` pixels tall at `(x, y)`, max at the top, with min/mid/max.
fn draw_bar(
    area: &Area,
    (x, y): (i32, i32),
    height: i32,
    (lo, hi): (f64, f64),
) -> anyhow::Result<()> {
    for k in 0..height {
        let v = hi - (hi - lo) * k as f64 / (height - 1).max(1) as f64;
        let c = colour(v, (lo, hi));
        area.draw(&Rectangle::new(
            [(x, y + k), (x + BAR_W, y + k + 1)],
            c.filled(),
        ))
        .map_err(draw_err)?;
    }
    let left = Pos::new(HPos::Left, VPos::Center);
    let tx = x + BAR_W + 6;
    label(area, &format!("{hi:+.3}"), (tx, y + 6), TEXT - 1.0, left)?;
    label(
        area,
        &format!("{:+.3}", 0.5 * (lo + hi)),
        (tx, y + height / 2),
        TEXT - 1.0,
        left,
    )?;
    label(
        area,
        &format!("{lo:+.3}"),
        (tx, y + height - 6),
        TEXT - 1.0,
        left,
    )
}

/// Writes `panels` stacked top to bottom to the PNG `path`, on one colour scale spanning the
/// finite values of all panels.
pub fn write_png(path: &Path, panels: &[Heatmap]) -> anyhow::Result<()> {
    anyhow::ensure!(!panels.is_empty(), "{}: no panels to draw", path.display());
    panels.iter().try_for_each(Heatmap::check)?;
    ensure_font()?;
    let range =
        value_range(panels.iter().flat_map(|p| p.values.iter().copied())).unwrap_or((0.0, 1.0));
    let layout = Layout::new(panels)?;
    let root = BitMapBackend::new(path, layout.size()).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let mut top = PAD;
    for (p, h) in panels.iter().zip(&layout.panel_h) {
        draw_panel(&root, &layout, p, top, range)?;
        top += h;
    }
    root.present()
        .map_err(|e| anyhow!("cannot write {}: {e:?}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_skips_missing_values_and_widens_flat_data() {
        assert_eq!(value_range([1.0, f64::NAN, -2.0, 0.5]), Some((-2.0, 1.0)));
        assert_eq!(value_range([f64::NAN]), None);
        let (lo, hi) = value_range([0.25, 0.25]).unwrap();
        assert!(lo < 0.25 && hi > 0.25);
    }

    #[test]
    fn ink_is_readable_on_both_ends_of_the_scale() {
        assert_eq!(ink(colour(0.0, (0.0, 1.0))), WHITE);
        assert_eq!(ink(colour(1.0, (0.0, 1.0))), BLACK);
    }

    #[test]
    fn mismatched_values_are_refused() {
        let h = Heatmap {
            title: "t".into(),
            rows: vec!["a".into()],
            cols: vec!["x".into(), "y".into()],
            x_label: String::new(),
            values: vec![1.0],
            marked: vec![],
        };
        let err = write_png(Path::new("/nonexistent/x.png"), &[h]).unwrap_err();
        assert!(err.to_string().contains("1 values for 1 × 2"), "{err}");
    }
}
