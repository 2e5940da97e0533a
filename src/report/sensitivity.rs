//! Score against a swept setting: the paper's label-noise curves (target score as the share
//! of corrupted factor labels grows) and Table 4's reading (target fractions 20 / 10 / 5 %).
//! Groups that are equal but for one swept key (`run.label_noise`, `run.target_fraction`)
//! form one series; a series with two values or more is drawn, per env, as the target score's
//! mean ± std over seeds (error bars) against the value. The numbers drawn are those of
//! `sensitivity.csv`, and equal the groups' rows of `table.csv`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::anyhow;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::curves::colour;
use super::font::{ensure_font, font};
use super::groups::{group_stat, Group, Stat, COLUMNS};
use super::runs::RunRecord;
use super::table::csv_field;

/// The keys a sensitivity figure sweeps, with its x-axis title.
pub const SWEPT: [(&str, &str); 2] = [
    (
        "run.label_noise",
        "factor-label noise p (share of expert states relabelled)",
    ),
    (
        "run.target_fraction",
        "target fraction (share of one expert trajectory)",
    ),
];

/// One value of the swept key: the group that has it, and its target scores.
#[derive(Clone, Debug)]
pub struct Point {
    pub x: f64,
    pub group: usize,
    pub oracle: Option<Stat>,
    pub expert: Option<Stat>,
}

/// Groups equal but for the swept key, by value.
#[derive(Clone, Debug)]
pub struct Series {
    /// Method and the variant label without the swept key (`ConTraIRL`, `C-AIRL
    /// encoder.x=1`).
    pub label: String,
    pub points: Vec<Point>,
}

/// The series of one env along one key.
#[derive(Clone, Debug)]
pub struct Sensitivity {
    pub env: String,
    pub key: &'static str,
    pub axis: &'static str,
    pub series: Vec<Series>,
}

impl Sensitivity {
    /// `sensitivity_<key's last part>_<env>.png`.
    pub fn file_name(&self) -> String {
        let short = self.key.rsplit('.').next().unwrap_or(self.key);
        format!("sensitivity_{short}_{}.png", self.env)
    }

    /// Oracle-normalised when every point has it, else expert-normalised.
    fn uses_oracle(&self) -> bool {
        self.series
            .iter()
            .all(|s| s.points.iter().all(|p| p.oracle.is_some()))
    }
}

/// Every env's series along every [`SWEPT`] key that has two values or more.
pub fn sensitivities(runs: &[RunRecord], groups: &[Group]) -> Vec<Sensitivity> {
    let mut out = Vec::new();
    let envs: std::collections::BTreeSet<&str> = groups.iter().map(|g| g.env.as_str()).collect();
    for env in envs {
        for (key, axis) in SWEPT {
            // groups by everything but `key`
            let mut buckets: Vec<(BTreeMap<String, String>, Vec<usize>)> = Vec::new();
            for (gi, g) in groups.iter().enumerate().filter(|(_, g)| g.env == env) {
                let mut rest = g.identity.clone();
                if rest.remove(key).is_none() {
                    continue;
                }
                match buckets.iter_mut().find(|(r, _)| *r == rest) {
                    Some((_, v)) => v.push(gi),
                    None => buckets.push((rest, vec![gi])),
                }
            }
            let mut series = Vec::new();
            for (_, members) in buckets {
                let mut points: Vec<Point> = members
                    .iter()
                    .filter_map(|&gi| {
                        let x = groups[gi].identity.get(key)?.parse::<f64>().ok()?;
                        Some(Point {
                            x,
                            group: gi,
                            oracle: group_stat(runs, &groups[gi], "target", COLUMNS[0].2),
                            expert: group_stat(runs, &groups[gi], "target", COLUMNS[1].2),
                        })
                    })
                    .collect();
                if points.len() < 2 {
                    continue;
                }
                points.sort_by(|a, b| a.x.total_cmp(&b.x));
                series.push(Series {
                    label: label_without(&groups[members[0]], key),
                    points,
                });
            }
            if !series.is_empty() {
                out.push(Sensitivity {
                    env: env.to_string(),
                    key,
                    axis,
                    series,
                });
            }
        }
    }
    out
}

/// The group's title without the `key=…` part of its label.
fn label_without(g: &Group, key: &str) -> String {
    let rest: Vec<&str> = g
        .label
        .split(", ")
        .filter(|p| *p != "preset" && !p.starts_with(&format!("{key}=")))
        .collect();
    if rest.is_empty() {
        g.method.clone()
    } else {
        format!("{} {}", g.method, rest.join(", "))
    }
}

pub const CSV_HEADER: &str = "env,key,series,group,value,seeds,target_oracle_mean,target_oracle_std,target_oracle_n,target_expert_mean,target_expert_std,target_expert_n\n";

/// `sensitivity.csv` lines of `s`.
pub fn csv_lines(s: &Sensitivity, groups: &[Group], out: &mut String) {
    let stat = |x: Option<Stat>| match x {
        Some(s) => format!("{},{},{}", s.mean, s.std, s.n),
        None => ",,".into(),
    };
    for series in &s.series {
        for p in &series.points {
            let _ = writeln!(
                out,
                "{},{},{},{},{},{},{},{}",
                s.env,
                s.key,
                csv_field(&series.label),
                groups[p.group].id,
                p.x,
                groups[p.group].runs.len(),
                stat(p.oracle),
                stat(p.expert)
            );
        }
    }
}

/// The markdown table of `s`: a row per series, a column per value.
pub fn markdown(s: &Sensitivity, groups: &[Group]) -> String {
    let mut xs: Vec<f64> = s
        .series
        .iter()
        .flat_map(|se| se.points.iter().map(|p| p.x))
        .collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup();
    let norm = if s.uses_oracle() { "oracle" } else { "expert" };
    let mut md = format!(
        "Target contexts, {norm}-normalised, mean ± std over seeds (group), against `{}`:\n\n| series |",
        s.key
    );
    for x in &xs {
        let _ = write!(md, " {x} |");
    }
    md.push_str("\n|---|");
    md.push_str(&"---:|".repeat(xs.len()));
    md.push('\n');
    for se in &s.series {
        let _ = write!(md, "| {} |", se.label);
        for x in &xs {
            let cell = se.points.iter().find(|p| p.x == *x).map(|p| {
                let st = if s.uses_oracle() { p.oracle } else { p.expert };
                let v = st.map_or("n/a".to_string(), |st| {
                    if st.n > 1 {
                        format!("{:.3} ± {:.3}", st.mean, st.std)
                    } else {
                        format!("{:.3}", st.mean)
                    }
                });
                format!("{v} ({})", groups[p.group].id)
            });
            let _ = write!(md, " {} |", cell.unwrap_or_default());
        }
        md.push('\n');
    }
    md
}

const W: u32 = 640;
const CHART_H: u32 = 380;
const LINE_H: u32 = 18;
const PAD: u32 = 12;

fn draw_err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing the sensitivity figure failed: {e:?}")
}

/// Writes `s` as a PNG: the score's mean per value joined by a line, ± std as error bars,
/// a legend of the series below.
pub fn write_png(path: &Path, s: &Sensitivity) -> anyhow::Result<()> {
    ensure_font()?;
    let oracle = s.uses_oracle();
    let value = |p: &Point| if oracle { p.oracle } else { p.expert };
    let pts: Vec<(f64, Stat)> = s
        .series
        .iter()
        .flat_map(|se| se.points.iter().filter_map(|p| Some((p.x, value(p)?))))
        .collect();
    anyhow::ensure!(!pts.is_empty(), "{}: no scores to draw", path.display());
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    for (x, st) in &pts {
        lo = lo.min(st.mean - st.std);
        hi = hi.max(st.mean + st.std);
        x0 = x0.min(*x);
        x1 = x1.max(*x);
    }
    lo = lo.min(0.0);
    hi = hi.max(1.0);
    let xpad = ((x1 - x0) * 0.08).max(1e-3);
    let h = CHART_H + s.series.len() as u32 * LINE_H + 3 * PAD;
    let root = BitMapBackend::new(path, (W, h)).into_drawing_area();
    root.fill(&WHITE).map_err(draw_err)?;
    let (chart_area, legend) = root.split_vertically(CHART_H);
    let norm = if oracle { "oracle" } else { "expert" };
    let mut chart = ChartBuilder::on(&chart_area)
        .caption(
            format!("{}: target contexts against {}", s.env, s.key),
            font(15.0),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(62)
        .build_cartesian_2d((x0 - xpad)..(x1 + xpad), (lo - 0.05)..(hi + 0.05))
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc(s.axis)
        .y_desc(format!("target score, {norm}-normalised"))
        .label_style(font(11.0))
        .axis_desc_style(font(12.0))
        .x_labels(8)
        .y_labels(8)
        // no "-0.0" tick
        .y_label_formatter(&|y| format!("{:.1}", if y.abs() < 0.05 { 0.0 } else { *y }))
        .light_line_style(RGBColor(246, 246, 246))
        .draw()
        .map_err(draw_err)?;
    let cap = (x1 - x0 + 2.0 * xpad) * 0.01;
    for (k, se) in s.series.iter().enumerate() {
        let col = colour(se.points[0].group);
        let line: Vec<(f64, Stat)> = se
            .points
            .iter()
            .filter_map(|p| Some((p.x, value(p)?)))
            .collect();
        chart
            .draw_series(std::iter::once(PathElement::new(
                line.iter().map(|(x, st)| (*x, st.mean)).collect::<Vec<_>>(),
                col.stroke_width(2),
            )))
            .map_err(draw_err)?;
        for (x, st) in &line {
            let (a, b) = (st.mean - st.std, st.mean + st.std);
            for seg in [
                vec![(*x, a), (*x, b)],
                vec![(x - cap, a), (x + cap, a)],
                vec![(x - cap, b), (x + cap, b)],
            ] {
                chart
                    .draw_series(std::iter::once(PathElement::new(seg, col.stroke_width(1))))
                    .map_err(draw_err)?;
            }
        }
        chart
            .draw_series(
                line.iter()
                    .map(|(x, st)| Circle::new((*x, st.mean), 4, col.filled())),
            )
            .map_err(draw_err)?;
        let y = (PAD + k as u32 * LINE_H + LINE_H / 2) as i32;
        legend
            .draw(&PathElement::new(
                vec![(70, y), (96, y)],
                col.stroke_width(2),
            ))
            .map_err(draw_err)?;
        let style = TextStyle::from(font(12.0))
            .pos(Pos::new(HPos::Left, VPos::Center))
            .color(&BLACK);
        legend
            .draw(&Text::new(se.label.clone(), (104, y), style))
            .map_err(draw_err)?;
    }
    root.present()
        .map_err(|e| anyhow!("cannot write {}: {e:?}", path.display()))
}
