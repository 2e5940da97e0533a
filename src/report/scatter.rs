//! Latent maps as PNG (see [`crate::irl::inspect::latent`]): one row per abstraction (Φ_d, Φ_g), three
//! panels per row — the same 2-D PCA map coloured by dynamics value, by goal value and by the
//! phase ψ — with the k-NN readout of each label in the panel's title.

use std::path::Path;

use anyhow::anyhow;
use plotters::prelude::*;

use super::curves::colour;
use super::font::{ensure_font, font};
use crate::irl::inspect::latent::{Label, LatentMaps};

const PANEL: u32 = 380;
const LEGEND_H: u32 = 64;
const PAD: u32 = 12;
const TITLE_H: u32 = 34;

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

fn draw_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing the latent maps failed: {e:?}")
}

/// A fixed pseudo-random drawing order, so no context is always painted over the others.
fn drawing_order(n: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 16);
    order
}

fn text(area: &Area, s: &str, at: (i32, i32), size: f64) -> anyhow::Result<()> {
    area.draw(&Text::new(s.to_string(), at, font(size)))
        .map_err(draw_err)
}

/// One panel: every point at its map position, coloured by `paint(point index)`.
fn draw_panel(
    area: &Area,
    caption: &str,
    xy: &[[f32; 2]],
    paint: &dyn Fn(usize) -> RGBColor,
) -> anyhow::Result<()> {
    let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
    for p in xy {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let pad = |a: usize| ((hi[a] - lo[a]) * 0.05).max(1e-3);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, font(13.0))
        .margin(8)
        .x_label_area_size(26)
        .y_label_area_size(40)
        .build_cartesian_2d(
            (lo[0] - pad(0))..(hi[0] + pad(0)),
            (lo[1] - pad(1))..(hi[1] + pad(1)),
        )
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("PC 1")
        .y_desc("PC 2")
        .label_style(font(10.0))
        .axis_desc_style(font(11.0))
        .x_labels(5)
        .y_labels(5)
        .x_label_formatter(&|x| format!("{x:.1}"))
        .y_label_formatter(&|y| format!("{y:.1}"))
        .light_line_style(RGBColor(246, 246, 246))
        .draw()
        .map_err(draw_err)?;
    chart
        .draw_series(drawing_order(xy.len()).into_iter().map(|i| {
            let p = xy[i];
            Circle::new((p[0], p[1]), 2, paint(i).mix(0.75).filled())
        }))
        .map_err(draw_err)?;
    Ok(())
}

/// A legend of named colours in one or two lines under a panel.
fn legend(area: &Area, names: &[String]) -> anyhow::Result<()> {
    let (mut x, mut y) = (44i32, 12i32);
    for (i, name) in names.iter().enumerate() {
        let w = 24 + 7 * name.chars().count() as i32;
        if x + w > PANEL as i32 - 4 {
            (x, y) = (44, y + 18);
        }
        area.draw(&Circle::new((x, y), 5, colour(i).filled()))
            .map_err(draw_err)?;
        text(area, name, (x + 9, y - 7), 12.0)?;
        x += w;
    }
    Ok(())
}

/// Writes `maps` to `path` under `title`.
pub fn write_png(path: &Path, title: &str, maps: &LatentMaps) -> anyhow::Result<()> {
    anyhow::ensure!(
        !maps.spaces.is_empty(),
        "{}: no latent space to draw",
        path.display()
    );
    ensure_font()?;
    let rows = maps.spaces.len() as u32;
    let w = 3 * PANEL + 2 * PAD;
    let h = TITLE_H + rows * (PANEL + LEGEND_H) + PAD;
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    text(&root, title, (PAD as i32, 10), 16.0)?;
    let pts = &maps.points;
    for (r, m) in maps.spaces.iter().enumerate() {
        let y = (TITLE_H + r as u32 * (PANEL + LEGEND_H)) as i32;
        for (c, label) in Label::ALL.iter().enumerate() {
            let x = (PAD + c as u32 * PANEL) as i32;
            let area = root.clone().shrink((x, y), (PANEL, PANEL + LEGEND_H));
            let (chart, key) = area.split_vertically(PANEL);
            let acc = m.accuracy[c];
            let chance = maps.chance[c];
            match label {
                Label::Dynamics | Label::Goal => {
                    let names = match label {
                        Label::Dynamics => &maps.dynamics_names,
                        _ => &maps.goal_names,
                    };
                    let caption = format!(
                        "{} by {} (k-NN {acc:.2}, chance {chance:.2})",
                        m.name,
                        label.name()
                    );
                    let paint = |i: usize| colour(label.of(&pts[i]));
                    draw_panel(&chart, &caption, &m.xy, &paint)?;
                    legend(&key, names)?;
                }
                Label::Context => {
                    let caption = format!("{} by phase ψ (context k-NN {acc:.2})", m.name);
                    let paint = |i: usize| ViridisRGB.get_color_normalized(pts[i].phase, 0.0, 1.0);
                    draw_panel(&chart, &caption, &m.xy, &paint)?;
                    for k in 0..=10 {
                        let v = k as f32 / 10.0;
                        let x0 = 44 + k * 22;
                        key.draw(&Rectangle::new(
                            [(x0, 6), (x0 + 22, 18)],
                            ViridisRGB.get_color_normalized(v, 0.0, 1.0).filled(),
                        ))
                        .map_err(draw_err)?;
                    }
                    text(&key, "ψ = 0", (44, 22), 11.0)?;
                    text(&key, "1", (44 + 10 * 22 + 10, 22), 11.0)?;
                }
            }
        }
    }
    root.present()
        .map_err(|e| anyhow!("cannot write {}: {e:?}", path.display()))
}
