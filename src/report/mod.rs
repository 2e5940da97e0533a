//! Figures and reports for people, drawn with `plotters` and an embedded font.
//!
//! - [`heatmap`]: labelled matrices (rows × columns) with a colour bar, stacked in panels;
//!   [`inspection`]: `reward-check`'s heat maps of the reward by phase and across contexts.
//! - [`font`]: the embedded DejaVu Sans every figure uses.
//! - [`scatter`]: latent maps (`reward-check`'s `latent.png`): 2-D maps coloured by factor and phase.
//! - [`runs`], [`groups`], [`table`], [`curves`]: `contrairl-gpu report` — run directories
//!   read, grouped over seeds, tabulated (markdown, CSV) and drawn as learning curves;
//!   [`sensitivity`]: the score against label noise and target fraction;
//!   [`provenance`]: the builds and CPUs that made a table's runs;
//!   [`write_report`] puts them together; [`fill`] regenerates a document's tables in place.
//! - [`video`]: policy videos (GIF, MP4) with a reward strip under the frames (`render`).

pub mod curves;
pub mod fill;
pub mod font;
pub mod groups;
pub mod heatmap;
pub mod inspection;
pub mod provenance;
pub mod runs;
pub mod scatter;
pub mod sensitivity;
pub mod table;
pub mod timings;
pub mod video;

use std::fmt::Write;
use std::path::{Path, PathBuf};

use crate::data::write_atomic;

use groups::Group;
use runs::RunRecord;

/// What a report was made from and wrote.
#[derive(Clone, Debug)]
pub struct Report {
    pub runs: Vec<RunRecord>,
    pub groups: Vec<Group>,
    /// Oracle runs left out (without `include_oracle`).
    pub skipped_oracles: usize,
    /// Files written, relative to the report directory.
    pub files: Vec<PathBuf>,
}

/// The runs to report: every run directory of `paths`, oracle runs only when asked.
pub fn read_runs(
    paths: &[PathBuf],
    include_oracle: bool,
) -> anyhow::Result<(Vec<RunRecord>, usize)> {
    let dirs = runs::expand(paths)?;
    let mut all = dirs
        .iter()
        .map(|d| runs::load(d))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let before = all.len();
    if !include_oracle {
        all.retain(|r| !r.is_oracle());
    }
    let skipped = before - all.len();
    anyhow::ensure!(
        !all.is_empty(),
        "no runs to report: the {skipped} run directories given are oracle runs (--include-oracle reports them)"
    );
    runs::name_runs(&mut all);
    Ok((all, skipped))
}

/// Copies the PNGs of `<run>/inspect/` (`reward-check`) to `out/heatmaps/<run>/`; the
/// copied paths relative to `out`.
fn copy_heatmaps(run: &RunRecord, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let dir = run.dir.join("inspect");
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    let mut pngs: Vec<PathBuf> = std::fs::read_dir(&dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    pngs.sort();
    let rel = Path::new("heatmaps").join(&run.name);
    std::fs::create_dir_all(out.join(&rel))?;
    pngs.iter()
        .map(|p| {
            let to = rel.join(p.file_name().expect("a file"));
            std::fs::copy(p, out.join(&to))
                .map_err(|e| anyhow::anyhow!("cannot copy {}: {e}", p.display()))?;
            Ok(to)
        })
        .collect()
}

const READING: &str = "Scores per run are means over its last `run.score_epochs` evaluated epochs (`irl::eval::scores`): oracle-normalised (R − R_random) / (R_oracle − R_random), expert-normalised R / R_expert, each averaged over the split's contexts; a row is the mean ± std (population) of those run means over its seeds (one seed: the value alone). r = Pearson r of learned vs ground-truth return across a run's epochs, per context, averaged the same way. Runs that differ only in `run.seed` (and `run.threads`) form one group; a variant is labelled by the keys in which it differs from its preset among those that vary between the env's groups. Unfinished runs (fewer epochs than configured) are scored on the epochs they have, listed in the last column.";

/// Reads the runs of `paths` and writes the report into `out`: `report.md`, `table.csv`,
/// `runs.csv`, `contexts.csv`, `curves.csv`, `curves_<env>_<split>.png`, `sensitivity.csv`
/// and `sensitivity_<key>_<env>.png` (where a key was swept), `timings.csv` (time by phase
/// per group, from the runs' own `timings.csv`), and the
/// `reward-check` heat maps of the runs that have them under `heatmaps/`.
pub fn write_report(paths: &[PathBuf], out: &Path, include_oracle: bool) -> anyhow::Result<Report> {
    let (runs, skipped_oracles) = read_runs(paths, include_oracle)?;
    let (groups, common) = groups::group(&runs);
    std::fs::create_dir_all(out)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", out.display()))?;
    let mut files = Vec::new();
    let put = |name: &str, text: &str, files: &mut Vec<PathBuf>| -> anyhow::Result<()> {
        write_atomic(&out.join(name), text.as_bytes())?;
        files.push(PathBuf::from(name));
        Ok(())
    };
    let mut md = format!(
        "# Report: {} runs in {} groups\n\n{READING}\n",
        runs.len(),
        groups.len()
    );
    if skipped_oracles > 0 {
        let _ = writeln!(md, "\n{skipped_oracles} oracle run directories were left out (`--include-oracle` reports them).");
    }
    md.push_str(
        "\n## Table 1: target contexts, oracle-normalised (n = seeds with the score; group)\n\n",
    );
    md.push_str(&table::matrix(&runs, &groups));
    let mut curves_csv = String::from(curves::CSV_HEADER);
    for (env, shared) in &common {
        let _ = writeln!(md, "\n## {env}\n");
        if !shared.is_empty() {
            let _ = writeln!(
                md,
                "Every group here has, beside its preset: `{}`.\n",
                shared.join("`, `")
            );
        }
        md.push_str(&table::env_table(&runs, &groups, env));
        let _ = writeln!(
            md,
            "\n{}",
            provenance::line(runs.iter().filter(|r| r.spec.env == *env))
        );
        for split in ["target", "source"] {
            let panels = curves::panels(&runs, &groups, env, split);
            curves::csv_lines(&panels, &groups, split, &mut curves_csv);
            if panels.is_empty() {
                continue;
            }
            let name = format!("curves_{env}_{split}.png");
            curves::write_png(
                &out.join(&name),
                &format!("{env}, {split} contexts: ground-truth return per epoch (mean over seeds, band min–max)"),
                &panels,
                &groups,
            )?;
            files.push(PathBuf::from(&name));
            let _ = writeln!(md, "\n![{env} {split} learning curves]({name})");
        }
    }
    let mut sens_csv = String::from(sensitivity::CSV_HEADER);
    let sens = sensitivity::sensitivities(&runs, &groups);
    if !sens.is_empty() {
        md.push_str("\n## Sensitivity: label noise and target fraction\n");
    }
    for s in &sens {
        sensitivity::csv_lines(s, &groups, &mut sens_csv);
        let name = s.file_name();
        sensitivity::write_png(&out.join(&name), s)?;
        files.push(PathBuf::from(&name));
        let _ = writeln!(md, "\n### {}, `{}`\n", s.env, s.key);
        md.push_str(&sensitivity::markdown(s, &groups));
        let _ = writeln!(md, "\n![{} against {}]({name})", s.env, s.key);
    }
    let times = timings::group_times(&runs, &groups)?;
    let mut times_csv = String::from(timings::CSV_HEADER);
    timings::csv_lines(&times, &groups, &mut times_csv);
    if !times.is_empty() {
        md.push_str("\n## Where the time goes (`timings.csv`)\n");
        md.push_str(&timings::cost_markdown(&times, &groups));
        md.push_str(&timings::markdown(&times, &groups));
    }
    md.push_str("\n## Runs\n\n| run | group | seed | epochs | scored epochs | targets, oracle-norm. | sources, oracle-norm. | directory |\n|---|---|---:|---|---|---:|---:|---|\n");
    let f = |x: Option<f64>| x.map(|v| format!("{v:.3}")).unwrap_or_else(|| "n/a".into());
    for g in &groups {
        for &i in &g.runs {
            let r = &runs[i];
            let scored = r
                .score_epochs()
                .map(|(a, b)| table::span(a, b))
                .unwrap_or_else(|| "not evaluated".into());
            let _ = writeln!(
                md,
                "| {} | {} | {} | {}/{} | {scored} | {} | {} | `{}` |",
                r.name,
                g.id,
                r.config.run.seed,
                r.epochs_done(),
                r.config.run.epochs,
                f(groups::run_value(r, "target", groups::COLUMNS[0].2)),
                f(groups::run_value(r, "source", groups::COLUMNS[2].2)),
                r.dir.display()
            );
        }
    }
    let mut maps = String::new();
    for r in &runs {
        let copied = copy_heatmaps(r, out)?;
        if copied.is_empty() {
            continue;
        }
        let _ = writeln!(maps, "\n### {}\n", r.name);
        for p in &copied {
            let _ = writeln!(maps, "![{}]({})", p.display(), p.display());
        }
        files.extend(copied);
    }
    md.push_str("\n## Reward heat maps (`reward-check`)\n");
    if maps.is_empty() {
        md.push_str(
            "\nNo run has `inspect/` yet: `contrairl-gpu reward-check --run RUN` makes it.\n",
        );
    } else {
        md.push_str(&maps);
    }
    if !maps.is_empty() {
        md.push_str("\nEach run's `latent.png` among them holds its latent maps (PCA of every abstraction of the expert states, coloured by factor and phase).\n");
    }
    put("table.csv", &table::table_csv(&runs, &groups), &mut files)?;
    put("runs.csv", &table::runs_csv(&runs, &groups), &mut files)?;
    put(
        "contexts.csv",
        &table::contexts_csv(&runs, &groups),
        &mut files,
    )?;
    put("curves.csv", &curves_csv, &mut files)?;
    put("sensitivity.csv", &sens_csv, &mut files)?;
    put("timings.csv", &times_csv, &mut files)?;
    put("report.md", &md, &mut files)?;
    Ok(Report {
        runs,
        groups,
        skipped_oracles,
        files,
    })
}
