//! The report's tables: the paper's Table 1 shape (method × env, target contexts,
//! oracle-normalised), one table per env with both normalisations of targets and sources,
//! and the CSVs behind them (`table.csv` per group, `runs.csv` per run, `contexts.csv` per
//! run and context).

use std::collections::BTreeMap;
use std::fmt::Write;

use super::groups::{group_stat, run_value, Group, Stat, COLUMNS};
use super::runs::RunRecord;

/// A CSV field, quoted when it holds a comma, a quote or a line break.
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn csv_line(fields: &[String]) -> String {
    let f: Vec<String> = fields.iter().map(|s| csv_field(s)).collect();
    f.join(",") + "\n"
}

fn num(x: Option<f64>) -> String {
    x.map(|v| format!("{v}")).unwrap_or_default()
}

/// `m ± s` (or `m` for one seed), `n/a` without values.
pub fn cell(s: Option<Stat>) -> String {
    match s {
        None => "n/a".into(),
        Some(s) if s.n == 1 => format!("{:.3}", s.mean),
        Some(s) => format!("{:.3} ± {:.3}", s.mean, s.std),
    }
}

/// Seeds evaluated, e.g. `2 (0, 1)`.
fn seeds(runs: &[RunRecord], g: &Group) -> (usize, String) {
    let s: Vec<String> = g
        .runs
        .iter()
        .filter(|&&i| !runs[i].rows.is_empty())
        .map(|&i| runs[i].config.run.seed.to_string())
        .collect();
    (s.len(), s.join(", "))
}

/// `a–b`, or `a` when they are equal.
pub fn span(a: usize, b: usize) -> String {
    if a == b {
        a.to_string()
    } else {
        format!("{a}–{b}")
    }
}

/// The epochs the scores average, per distinct range (`16–20`, or `6–10; 16–20`).
pub fn epochs_averaged(runs: &[RunRecord], g: &Group) -> String {
    let mut ranges: Vec<(usize, usize)> = g
        .runs
        .iter()
        .filter_map(|&i| runs[i].score_epochs())
        .collect();
    ranges.sort_unstable();
    ranges.dedup();
    let r: Vec<String> = ranges.iter().map(|&(a, b)| span(a, b)).collect();
    r.join("; ")
}

/// `name: done/configured` of the group's unfinished runs.
pub fn unfinished(runs: &[RunRecord], g: &Group) -> String {
    let u: Vec<String> = g
        .runs
        .iter()
        .map(|&i| &runs[i])
        .filter(|r| r.unfinished())
        .map(|r| format!("{}: {}/{}", r.name, r.epochs_done(), r.config.run.epochs))
        .collect();
    u.join("; ")
}

/// Table 1's shape: a row per (method, variant), a column per env, the target contexts'
/// oracle-normalised score (mean ± std over seeds; the seeds that have it and the group in
/// brackets).
pub fn matrix(runs: &[RunRecord], groups: &[Group]) -> String {
    let envs = super::groups::envs(groups);
    let mut rows: Vec<String> = Vec::new();
    let mut cells: BTreeMap<(String, &str), String> = BTreeMap::new();
    for g in groups {
        let title = g.title();
        if !rows.contains(&title) {
            rows.push(title.clone());
        }
        let s = group_stat(runs, g, "target", COLUMNS[0].2);
        let n = s.map_or(0, |s| s.n);
        cells.insert(
            (title, g.env.as_str()),
            format!("{} (n={n}; {})", cell(s), g.id),
        );
    }
    let mut out = format!("| method | {} |\n|---|", envs.join(" | "));
    out.push_str(&"---:|".repeat(envs.len()));
    out.push('\n');
    for r in &rows {
        let c: Vec<String> = envs
            .iter()
            .map(|e| {
                cells
                    .get(&(r.clone(), *e))
                    .cloned()
                    .unwrap_or_else(|| "—".into())
            })
            .collect();
        let _ = writeln!(out, "| {r} | {} |", c.join(" | "));
    }
    out
}

/// What a group's runs read and how much reward learning they get (its first run's config;
/// a group's runs share it): the method's own words, or the oracle's.
pub fn reading(runs: &[RunRecord], g: &Group) -> String {
    let r = &runs[g.runs[0]];
    if r.is_oracle() {
        "SAC on the true reward".into()
    } else {
        crate::irl::registry::reading(r.spec.method, &r.config)
    }
}

/// One env's table: a row per group, its reading and budget, both normalisations of targets
/// and sources, r, seeds, epochs averaged, unfinished runs.
pub fn env_table(runs: &[RunRecord], groups: &[Group], env: &str) -> String {
    let mut out = String::from(
        "| group | method | variant | reading and reward-learning budget | targets, oracle-norm. | targets, expert-norm. | sources, oracle-norm. | sources, expert-norm. | r targets | r sources | seeds | epochs averaged | unfinished |\n|---|---|---|---|---:|---:|---:|---:|---:|---:|---|---|---|\n",
    );
    for g in groups.iter().filter(|g| g.env == env) {
        let (n, list) = seeds(runs, g);
        // a seed without the score (e.g. no oracle for its seed) is said beside the cell
        let stats: Vec<String> = COLUMNS
            .iter()
            .map(|(split, _, f)| {
                let s = group_stat(runs, g, split, *f);
                match s {
                    Some(st) if st.n < n => format!("{} (n={})", cell(s), st.n),
                    _ => cell(s),
                }
            })
            .collect();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {n} ({list}) | {} | {} |",
            g.id,
            g.method,
            g.label.replace('|', "\\|"),
            reading(runs, g).replace('|', "\\|"),
            stats.join(" | "),
            epochs_averaged(runs, g),
            unfinished(runs, g),
        );
    }
    for g in groups.iter().filter(|g| g.env == env) {
        if let Some(note) = repeated_seeds(runs, g) {
            let _ = writeln!(out, "\n{}: {note}", g.id);
        }
    }
    out
}

/// A note when a group holds one seed twice (same config and seed: demos or code may have
/// changed between the runs, which the run directory does not record).
pub fn repeated_seeds(runs: &[RunRecord], g: &Group) -> Option<String> {
    let mut by_seed: BTreeMap<u64, Vec<&str>> = BTreeMap::new();
    for &i in &g.runs {
        by_seed
            .entry(runs[i].config.run.seed)
            .or_default()
            .push(runs[i].name.as_str());
    }
    let twice: Vec<String> = by_seed
        .iter()
        .filter(|(_, v)| v.len() > 1)
        .map(|(s, v)| format!("seed {s} in {}", v.join(", ")))
        .collect();
    (!twice.is_empty()).then(|| {
        format!(
            "{} — the same config and seed more than once; check that the demos or the code did not change between them.",
            twice.join("; ")
        )
    })
}

/// `table.csv`: one line per group.
pub fn table_csv(runs: &[RunRecord], groups: &[Group]) -> String {
    let mut head = vec![
        "group",
        "env",
        "method",
        "variant",
        "reading",
        "seeds",
        "runs",
        "score_epochs",
        "epochs_averaged",
        "unfinished",
    ]
    .into_iter()
    .map(String::from)
    .collect::<Vec<_>>();
    for (split, name, _) in COLUMNS {
        for part in ["mean", "std", "n"] {
            head.push(format!("{split}_{name}_{part}"));
        }
    }
    let mut out = csv_line(&head);
    for g in groups {
        let (n, _) = seeds(runs, g);
        let names: Vec<&str> = g.runs.iter().map(|&i| runs[i].name.as_str()).collect();
        let mut f = vec![
            g.id.clone(),
            g.env.clone(),
            g.method.clone(),
            g.label.clone(),
            reading(runs, g),
            n.to_string(),
            names.join(";"),
            runs[g.runs[0]].config.run.score_epochs.to_string(),
            epochs_averaged(runs, g),
            unfinished(runs, g),
        ];
        for (split, _, score) in COLUMNS {
            let s = group_stat(runs, g, split, score);
            f.push(num(s.map(|s| s.mean)));
            f.push(num(s.map(|s| s.std)));
            f.push(s.map_or(0, |s| s.n).to_string());
        }
        out.push_str(&csv_line(&f));
    }
    out
}

/// `runs.csv`: one line per run with its split means.
pub fn runs_csv(runs: &[RunRecord], groups: &[Group]) -> String {
    let mut head: Vec<String> = [
        "run",
        "group",
        "dir",
        "seed",
        "epochs_done",
        "epochs",
        "first_scored_epoch",
        "last_scored_epoch",
    ]
    .map(String::from)
    .to_vec();
    for (split, name, _) in COLUMNS {
        head.push(format!("{split}_{name}"));
    }
    let mut out = csv_line(&head);
    for g in groups {
        for &i in &g.runs {
            let r = &runs[i];
            let (a, b) = r.score_epochs().unzip();
            let mut f = vec![
                r.name.clone(),
                g.id.clone(),
                r.dir.display().to_string(),
                r.config.run.seed.to_string(),
                r.epochs_done().to_string(),
                r.config.run.epochs.to_string(),
                a.map(|x| x.to_string()).unwrap_or_default(),
                b.map(|x| x.to_string()).unwrap_or_default(),
            ];
            for (split, _, score) in COLUMNS {
                f.push(num(run_value(r, split, score)));
            }
            out.push_str(&csv_line(&f));
        }
    }
    out
}

/// `contexts.csv`: one line per run and context (the scores of `irl::eval::scores`).
pub fn contexts_csv(runs: &[RunRecord], groups: &[Group]) -> String {
    let mut out = String::from("run,group,seed,context,split,learner,learner_std,epochs,episodes,random,expert,oracle,oracle_normalized,expert_normalized,pearson_r\n");
    for g in groups {
        for &i in &g.runs {
            let r = &runs[i];
            for s in &r.scores {
                out.push_str(&csv_line(&[
                    r.name.clone(),
                    g.id.clone(),
                    r.config.run.seed.to_string(),
                    s.context.clone(),
                    s.split.clone(),
                    s.learner.to_string(),
                    s.learner_std.to_string(),
                    s.epochs.to_string(),
                    s.episodes.to_string(),
                    s.random.to_string(),
                    s.expert.to_string(),
                    num(s.oracle),
                    num(s.oracle_normalized),
                    num(s.expert_normalized),
                    num(s.pearson_r),
                ]));
            }
        }
    }
    out
}
