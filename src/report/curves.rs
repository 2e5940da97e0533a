//! Learning curves as PNG: per env and split, one panel per context, the ground-truth return
//! over epochs of every group (mean over its seeds, a min–max band with ≥ 2 seeds), the
//! expert's and the oracle's returns as dashed lines, and per group the context's Pearson r
//! of learned vs ground-truth return (mean over seeds) in the panel's legend (paper Fig. 3's
//! reading). The numbers drawn are those of `curves.csv`.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::anyhow;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::font::{ensure_font, font};
use super::groups::Group;
use super::runs::RunRecord;

/// One group's curve in one context: `(epoch, mean, min, max, seeds)` by epoch.
#[derive(Clone, Debug, PartialEq)]
pub struct Curve {
    pub group: usize,
    pub points: Vec<(usize, f64, f64, f64, usize)>,
    /// Learned return (mean over seeds) at the same epochs.
    pub learned: Vec<f64>,
    /// Mean over seeds of the context's Pearson r.
    pub r: Option<f64>,
}

/// One panel: a context and the curves of every group that has it.
#[derive(Clone, Debug)]
pub struct Panel {
    pub context: String,
    pub curves: Vec<Curve>,
    /// Mean expert return of the runs' demos; mean oracle return of the runs' oracles.
    pub expert: Option<f64>,
    pub oracle: Option<f64>,
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The panels of `env`'s contexts of `split`, in table order.
pub fn panels(runs: &[RunRecord], groups: &[Group], env: &str, split: &str) -> Vec<Panel> {
    let mut contexts: Vec<String> = Vec::new();
    for g in groups.iter().filter(|g| g.env == env) {
        for &i in &g.runs {
            for r in runs[i].rows.iter().filter(|r| r.split == split) {
                if !contexts.contains(&r.context) {
                    contexts.push(r.context.clone());
                }
            }
        }
    }
    contexts
        .into_iter()
        .map(|context| {
            let (mut expert, mut oracle) = (Vec::new(), Vec::new());
            let mut curves = Vec::new();
            for (gi, g) in groups.iter().enumerate().filter(|(_, g)| g.env == env) {
                let mut by_epoch: BTreeMap<usize, (Vec<f64>, Vec<f64>)> = BTreeMap::new();
                let mut rs = Vec::new();
                for &i in &g.runs {
                    let run = &runs[i];
                    for r in run.rows.iter().filter(|r| r.context == context) {
                        let e = by_epoch.entry(r.epoch).or_default();
                        e.0.push(r.ground_truth_return);
                        e.1.push(r.learned_return);
                    }
                    if let Some(s) = run.scores.iter().find(|s| s.context == context) {
                        expert.push(s.expert);
                        oracle.extend(s.oracle);
                        rs.extend(s.pearson_r);
                    }
                }
                if by_epoch.is_empty() {
                    continue;
                }
                let points = by_epoch
                    .iter()
                    .map(|(&e, (gt, _))| {
                        let lo = gt.iter().copied().fold(f64::INFINITY, f64::min);
                        let hi = gt.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                        (e, mean(gt).unwrap_or(0.0), lo, hi, gt.len())
                    })
                    .collect();
                let learned = by_epoch
                    .values()
                    .map(|(_, l)| mean(l).unwrap_or(0.0))
                    .collect();
                curves.push(Curve {
                    group: gi,
                    points,
                    learned,
                    r: mean(&rs),
                });
            }
            Panel {
                context,
                curves,
                expert: mean(&expert),
                oracle: mean(&oracle),
            }
        })
        .collect()
}

/// `curves.csv` lines of `panels` (header written by the caller).
pub fn csv_lines(panels: &[Panel], groups: &[Group], split: &str, out: &mut String) {
    for p in panels {
        for c in &p.curves {
            let g = &groups[c.group];
            for ((e, m, lo, hi, n), l) in c.points.iter().zip(&c.learned) {
                let opt = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
                out.push_str(&format!(
                    "{},{},{},{split},{e},{n},{m},{lo},{hi},{l},{},{},{}\n",
                    g.id,
                    g.env,
                    p.context,
                    opt(p.expert),
                    opt(p.oracle),
                    opt(c.r),
                ));
            }
        }
    }
}

/// The header of `curves.csv`.
pub const CSV_HEADER: &str = "group,env,context,split,epoch,seeds,ground_truth_mean,ground_truth_min,ground_truth_max,learned_mean,expert,oracle,pearson_r\n";

/// Tableau 10: the colour of group `i`.
pub fn colour(i: usize) -> RGBColor {
    const C: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    C[i % C.len()]
}

const PANEL_W: u32 = 460;
const CHART_H: u32 = 300;
const LINE_H: u32 = 17;
const PAD: u32 = 12;
const TITLE_H: u32 = 34;
const EXPERT: RGBColor = BLACK;
const ORACLE: RGBColor = RGBColor(120, 120, 120);

fn draw_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing the learning curves failed: {e:?}")
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

fn text(area: &Area, s: &str, at: (i32, i32), size: f64, colour: RGBColor) -> anyhow::Result<()> {
    let style = TextStyle::from(font(size))
        .pos(Pos::new(HPos::Left, VPos::Center))
        .color(&colour);
    area.draw(&Text::new(s.to_string(), at, style))
        .map_err(draw_err)
}

/// A legend swatch: a short line (dashed when asked) at `(x, y)`.
fn swatch(area: &Area, (x, y): (i32, i32), c: RGBColor, dashed: bool) -> anyhow::Result<()> {
    let parts: Vec<(i32, i32)> = if dashed {
        vec![(0, 6), (10, 16), (20, 26)]
    } else {
        vec![(0, 26)]
    };
    for (a, b) in parts {
        area.draw(&PathElement::new(
            vec![(x + a, y), (x + b, y)],
            c.stroke_width(2),
        ))
        .map_err(draw_err)?;
    }
    Ok(())
}

/// Legend lines under a panel: a group per line with its r, then expert and oracle.
fn legend_lines(p: &Panel) -> usize {
    p.curves.len() + 1
}

fn draw_panel(
    area: &Area,
    p: &Panel,
    groups: &[Group],
    epochs: (usize, usize),
) -> anyhow::Result<()> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for c in &p.curves {
        for &(_, _, a, b, _) in &c.points {
            lo = lo.min(a);
            hi = hi.max(b);
        }
    }
    for v in [p.expert, p.oracle].into_iter().flatten() {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.06).max(1e-3);
    let (x0, x1) = (epochs.0 as f64 - 0.5, epochs.1 as f64 + 0.5);
    let (chart_area, legend) = area.split_vertically(CHART_H);
    let mut chart = ChartBuilder::on(&chart_area)
        .caption(&p.context, font(14.0))
        .margin(8)
        .x_label_area_size(34)
        .y_label_area_size(62)
        .build_cartesian_2d(x0..x1, (lo - pad)..(hi + pad))
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc("ground-truth return")
        .label_style(font(11.0))
        .axis_desc_style(font(12.0))
        .x_labels(8)
        .y_labels(6)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.0}"))
        .light_line_style(RGBColor(246, 246, 246))
        .draw()
        .map_err(draw_err)?;
    // dashed references across the whole epoch axis
    for (v, c) in [(p.expert, EXPERT), (p.oracle, ORACLE)] {
        let Some(v) = v else { continue };
        let step = (x1 - x0) / 40.0;
        let dashes = (0..40).step_by(2).map(|k| {
            let a = x0 + k as f64 * step;
            PathElement::new(vec![(a, v), (a + step, v)], c.stroke_width(2))
        });
        chart.draw_series(dashes).map_err(draw_err)?;
    }
    for c in &p.curves {
        let col = colour(c.group);
        if c.points.iter().any(|p| p.4 >= 2) {
            let mut band: Vec<(f64, f64)> = c.points.iter().map(|p| (p.0 as f64, p.3)).collect();
            band.extend(c.points.iter().rev().map(|p| (p.0 as f64, p.2)));
            chart
                .draw_series(std::iter::once(Polygon::new(band, col.mix(0.2).filled())))
                .map_err(draw_err)?;
        }
        let line: Vec<(f64, f64)> = c.points.iter().map(|p| (p.0 as f64, p.1)).collect();
        chart
            .draw_series(std::iter::once(PathElement::new(
                line.clone(),
                col.stroke_width(2),
            )))
            .map_err(draw_err)?;
        chart
            .draw_series(line.iter().map(|&pt| Circle::new(pt, 3, col.filled())))
            .map_err(draw_err)?;
    }
    let mut y = LINE_H as i32 / 2 + 2;
    for c in &p.curves {
        let g = &groups[c.group];
        swatch(&legend, (70, y), colour(c.group), false)?;
        let r =
            c.r.map(|r| format!("{r:+.2}"))
                .unwrap_or_else(|| "n/a".into());
        text(
            &legend,
            &format!("{}  r = {r}", g.id),
            (102, y),
            12.0,
            BLACK,
        )?;
        y += LINE_H as i32;
    }
    swatch(&legend, (70, y), EXPERT, true)?;
    let f = |v: Option<f64>| v.map(|v| format!("{v:.0}")).unwrap_or_else(|| "n/a".into());
    text(
        &legend,
        &format!("expert {}", f(p.expert)),
        (102, y),
        12.0,
        BLACK,
    )?;
    swatch(&legend, (230, y), ORACLE, true)?;
    text(
        &legend,
        &format!("oracle {}", f(p.oracle)),
        (262, y),
        12.0,
        BLACK,
    )
}

/// Writes the panels of one env and split to `path`: a title, a grid of up to three panels
/// per row, and a legend of the groups (id, method and variant) at the bottom.
pub fn write_png(
    path: &Path,
    title: &str,
    panels: &[Panel],
    groups: &[Group],
) -> anyhow::Result<()> {
    anyhow::ensure!(
        !panels.is_empty(),
        "{}: no contexts to draw",
        path.display()
    );
    ensure_font()?;
    let cols = panels.len().min(3) as u32;
    let rows = (panels.len() as u32).div_ceil(cols);
    let legend_h = panels.iter().map(legend_lines).max().unwrap_or(1) as u32 * LINE_H + PAD;
    let panel_h = CHART_H + legend_h;
    let mut shown: Vec<usize> = panels
        .iter()
        .flat_map(|p| p.curves.iter().map(|c| c.group))
        .collect();
    shown.sort_unstable();
    shown.dedup();
    let key_h = shown.len() as u32 * LINE_H + PAD;
    let w = cols * PANEL_W + 2 * PAD;
    let h = TITLE_H + rows * panel_h + key_h + PAD;
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    text(&root, title, (PAD as i32, TITLE_H as i32 / 2), 16.0, BLACK)?;
    let epochs = panels
        .iter()
        .flat_map(|p| p.curves.iter().flat_map(|c| c.points.iter().map(|p| p.0)))
        .fold((usize::MAX, 0), |(a, b), e| (a.min(e), b.max(e)));
    let epochs = if epochs.0 > epochs.1 { (1, 1) } else { epochs };
    for (k, p) in panels.iter().enumerate() {
        let (r, c) = (k as u32 / cols, k as u32 % cols);
        let x = (PAD + c * PANEL_W) as i32;
        let y = (TITLE_H + r * panel_h) as i32;
        let area = root.clone().shrink((x, y), (PANEL_W, panel_h));
        draw_panel(&area, p, groups, epochs)?;
    }
    let mut y = (TITLE_H + rows * panel_h) as i32 + LINE_H as i32 / 2;
    for &g in &shown {
        swatch(&root, (PAD as i32 + 8, y), colour(g), false)?;
        let gr = &groups[g];
        text(
            &root,
            &format!("{}  {}", gr.id, gr.title()),
            (PAD as i32 + 42, y),
            12.0,
            BLACK,
        )?;
        y += LINE_H as i32;
    }
    root.present()
        .map_err(|e| anyhow!("cannot write {}: {e:?}", path.display()))
}
