//! `contrairl-gpu report` over tiny real CPU runs on the shipped Swimmer demos: two seeds of
//! one config form one group, a `run.label_noise` variant (left unfinished) another; the
//! markdown and CSV tables agree with each other and with the runs' metrics, the learning-curve
//! PNGs decode and are not blank, `reward-check` heat maps are copied, oracle runs are left
//! out unless asked, and bad input is one clear `error:` line.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use contrairl_gpu::engine::CpuBackend;
use contrairl_gpu::irl::eval::metrics::read_rows;
use contrairl_gpu::irl::method::Method;
use contrairl_gpu::irl::run::{provenance, train_new, Quiet};

use crate::common::{config, png_pixels, spec, tiny, BIN};

fn train(dir: &Path, seed: u64, extra: &str) {
    let text = tiny("epochs = 2\nscore_epochs = 2\n")
        .replace("[encoder]", &format!("seed = {seed}\n{extra}[encoder]"));
    let config = config(&text);
    train_new(
        &CpuBackend::new(),
        dir,
        &spec(Method::Contrairl),
        &config,
        &mut Quiet,
    )
    .unwrap();
}

fn report(args: &[&Path]) -> Output {
    Command::new(BIN).arg("report").args(args).output().unwrap()
}

/// Splits CSV lines, honouring quoted fields.
fn csv(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .map(|l| {
            let (mut out, mut cur, mut quoted) = (Vec::new(), String::new(), false);
            for ch in l.chars() {
                match (ch, quoted) {
                    ('"', _) => quoted = !quoted,
                    (',', false) => out.push(std::mem::take(&mut cur)),
                    (c, _) => cur.push(c),
                }
            }
            out.push(cur);
            out
        })
        .collect()
}

/// Column `name` of the CSV rows (header first).
fn col<'a>(rows: &'a [Vec<String>], row: &'a [String], name: &str) -> &'a str {
    let i = rows[0]
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    &row[i]
}

/// Decodes a PNG fully; `(width, height, distinct RGB colours, share of non-white pixels)`.
fn decode_png(path: &Path) -> (u32, u32, usize, f64) {
    let (width, height, pixels) = png_pixels(path);
    let colours: std::collections::HashSet<[u8; 3]> = pixels.iter().copied().collect();
    let ink = pixels.iter().filter(|p| **p != [255, 255, 255]).count();
    (
        width,
        height,
        colours.len(),
        ink as f64 / pixels.len() as f64,
    )
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn report_groups_seeds_and_writes_tables_curves_and_maps() {
    let tmp = tempfile::tempdir().unwrap();
    let runs = tmp.path().join("runs");
    let (a0, a1, noisy) = (runs.join("a-s0"), runs.join("a-s1"), runs.join("noisy-s0"));
    train(&a0, 0, "");
    train(&a1, 1, "");
    train(&noisy, 0, "label_noise = 0.1\n");
    // the variant as if interrupted after its first epoch
    let metrics = noisy.join("metrics.jsonl");
    let first: String = std::fs::read_to_string(&metrics)
        .unwrap()
        .lines()
        .filter(|l| l.contains("\"epoch\":1,"))
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(first.lines().count(), 6, "{first}");
    std::fs::write(&metrics, first).unwrap();
    // an oracle run (SAC on the ground truth) beside them, and reward-check maps of one run
    let oracle = runs.join("oracle-s0");
    copy_dir(&a0, &oracle);
    let cfg = std::fs::read_to_string(oracle.join("config.toml")).unwrap();
    assert!(cfg.contains("reward = \"contrairl\""), "{cfg}");
    std::fs::write(
        oracle.join("config.toml"),
        cfg.replace("reward = \"contrairl\"", "reward = \"ground-truth\""),
    )
    .unwrap();
    std::fs::create_dir_all(a0.join("inspect")).unwrap();
    std::fs::write(a0.join("inspect/preference.png"), b"png bytes").unwrap();

    let out_dir = tmp.path().join("report");
    let out = report(&[&runs, Path::new("--out"), &out_dir]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("3 runs in 2 groups (1 oracle runs left out)"),
        "{stdout}"
    );

    // table.csv: the two seeds in one group, the variant apart and marked unfinished
    let table = csv(&out_dir.join("table.csv"));
    assert_eq!(table.len(), 3, "{table:?}");
    let (g1, g2) = (&table[1], &table[2]);
    assert_eq!(col(&table, g1, "group"), "G1");
    assert_eq!(col(&table, g1, "variant"), "preset");
    assert_eq!(col(&table, g1, "seeds"), "2");
    assert_eq!(col(&table, g1, "runs"), "a-s0;a-s1");
    assert_eq!(col(&table, g1, "epochs_averaged"), "1–2");
    assert_eq!(col(&table, g1, "unfinished"), "");
    assert_eq!(col(&table, g2, "runs"), "noisy-s0");
    let label = col(&table, g2, "variant");
    assert_eq!(label, "run.label_noise=0.1");
    assert_eq!(col(&table, g2, "epochs_averaged"), "1");
    assert_eq!(col(&table, g2, "unfinished"), "noisy-s0: 1/2");

    // the group's mean is the mean of its runs' values (runs.csv)
    let per_run = csv(&out_dir.join("runs.csv"));
    for score in ["target_expert", "source_expert"] {
        let v: Vec<f64> = per_run[1..]
            .iter()
            .filter(|r| col(&per_run, r, "group") == "G1")
            .filter_map(|r| col(&per_run, r, score).parse().ok())
            .collect();
        assert_eq!(v.len(), 2, "{score}");
        let mean: f64 = col(&table, g1, &format!("{score}_mean")).parse().unwrap();
        assert!(close(mean, (v[0] + v[1]) / 2.0), "{score}: {mean} vs {v:?}");
    }
    // the curves are the seeds' metrics: mean, min, max per epoch and context
    let curves = csv(&out_dir.join("curves.csv"));
    let (ra, rb) = (
        read_rows(&a0.join("metrics.jsonl")).unwrap(),
        read_rows(&a1.join("metrics.jsonl")).unwrap(),
    );
    let g1_rows: Vec<&Vec<String>> = curves[1..].iter().filter(|r| r[0] == "G1").collect();
    assert_eq!(g1_rows.len(), 6 * 2, "6 contexts × 2 epochs");
    for r in g1_rows {
        let (ctx, epoch): (&str, usize) = (
            col(&curves, r, "context"),
            col(&curves, r, "epoch").parse().unwrap(),
        );
        let gt = |rows: &[contrairl_gpu::irl::eval::metrics::MetricsRow]| {
            rows.iter()
                .find(|m| m.context == ctx && m.epoch == epoch)
                .unwrap()
                .ground_truth_return
        };
        let (x, y) = (gt(&ra), gt(&rb));
        let f = |c: &str| col(&curves, r, c).parse::<f64>().unwrap();
        assert_eq!(col(&curves, r, "seeds"), "2");
        assert!(close(f("ground_truth_mean"), (x + y) / 2.0), "{r:?}");
        assert!(
            close(f("ground_truth_min"), x.min(y)) && close(f("ground_truth_max"), x.max(y)),
            "{r:?}"
        );
    }
    let contexts = csv(&out_dir.join("contexts.csv"));
    assert_eq!(contexts.len(), 1 + 3 * 6, "a line per run and context");

    // the markdown: Table 1, the env table, figures and maps referenced
    let md = std::fs::read_to_string(out_dir.join("report.md")).unwrap();
    for s in [
        "## Table 1",
        "| ConTraIRL | ",
        "| G1 | ConTraIRL | preset |",
        "| 2 (0, 1) | 1–2 |",
        "| G2 | ConTraIRL | run.label_noise=0.1 |",
        "noisy-s0: 1/2",
        "1 oracle run directories were left out",
        "![swimmer target learning curves](curves_swimmer_target.png)",
        "heatmaps/a-s0/preference.png",
        "holds its latent maps",
        "## Where the time goes",
        "| × ConTraIRL |",
        "| G1 | swimmer | ConTraIRL | preset |",
        "mean of 2 epochs after the first",
        "| sac update | ",
    ] {
        assert!(md.contains(s), "`{s}` missing:\n{md}");
    }
    assert!(out_dir.join("heatmaps/a-s0/preference.png").is_file());
    // every run recorded the build that made it: one provenance entry for the three
    let provenance = format!(
        "Provenance: commit {} ({} build), cpu (",
        provenance::BUILD_COMMIT,
        provenance::BUILD_PROFILE
    );
    let line = md
        .lines()
        .find(|l| l.starts_with(&provenance))
        .unwrap_or_else(|| panic!("`{provenance}` missing:\n{md}"));
    assert!(line.ends_with(" — 3 runs."), "{line}");
    assert_eq!(provenance::read(&a0).unwrap().len(), 1);
    fill_reproduces_the_table_and_catches_an_edited_figure(tmp.path(), &runs);
    // time by phase per group: G1's phases add up to its epoch
    let times = csv(&out_dir.join("timings.csv"));
    let g1: Vec<&Vec<String>> = times.iter().skip(1).filter(|r| r[0] == "G1").collect();
    let secs = |r: &Vec<String>| r[4].parse::<f64>().unwrap();
    let epoch = g1
        .iter()
        .find(|r| r[3] == "epoch")
        .map(|r| secs(r))
        .unwrap();
    let parts: f64 = g1.iter().filter(|r| r[3] != "epoch").map(|r| secs(r)).sum();
    assert!(
        (parts - epoch).abs() < 1e-3 * epoch.max(1.0),
        "{parts} vs {epoch}"
    );
    // beside every phase its CPU seconds and CPU share; the epoch's CPU share is in the
    // cost table and each group's heading
    let epoch_row = g1.iter().find(|r| r[3] == "epoch").unwrap();
    let (cpu, share): (f64, f64) = (
        col(&times, epoch_row, "cpu_seconds_per_epoch")
            .parse()
            .unwrap(),
        col(&times, epoch_row, "cpu_share").parse().unwrap(),
    );
    assert!(cpu > 0.0 && share > 0.0 && share < 4.0, "{cpu} {share}");
    assert!(md.contains("| CPU share | threads |"), "{md}");
    assert!(md.contains("; CPU "), "{md}");
    // the cost table: G1 is the env's ConTraIRL reference, so its ratio is 1
    let row = md
        .lines()
        .find(|l| l.starts_with("| G1 | swimmer | ConTraIRL | preset |"))
        .unwrap();
    assert!(row.contains(" | 1.00 | "), "{row}");
    for (png, panels) in [
        ("curves_swimmer_target.png", 3),
        ("curves_swimmer_source.png", 3),
    ] {
        let (w, h, colours, ink) = decode_png(&out_dir.join(png));
        assert!(
            w >= 3 * 400 && (400..4000).contains(&h),
            "{png}: {w}×{h} for {panels} panels"
        );
        assert!(colours > 50, "{png}: only {colours} colours");
        assert!(ink > 0.03, "{png}: {:.1}% non-white, blank?", 100.0 * ink);
    }

    // the label-noise curve: one series (ConTraIRL) through p = 0 (G1) and p = 0.1 (G2),
    // the same numbers as the groups' rows of table.csv
    let sens = csv(&out_dir.join("sensitivity.csv"));
    assert_eq!(sens.len(), 3, "{sens:?}");
    for (row, group, x) in [(&sens[1], "G1", 0.0), (&sens[2], "G2", 0.1)] {
        assert_eq!(col(&sens, row, "key"), "run.label_noise");
        assert_eq!(col(&sens, row, "series"), "ConTraIRL");
        assert_eq!(col(&sens, row, "group"), group);
        assert!(close(col(&sens, row, "value").parse().unwrap(), x));
        let trow = table[1..].iter().find(|t| t[0] == group).unwrap();
        for score in [
            "target_expert_mean",
            "target_expert_std",
            "target_oracle_mean",
        ] {
            assert_eq!(
                col(&sens, row, score),
                col(&table, trow, score),
                "{group} {score}"
            );
        }
    }
    assert!(
        md.contains("![swimmer against run.label_noise](sensitivity_label_noise_swimmer.png)"),
        "{md}"
    );
    let (w, h, colours, ink) = decode_png(&out_dir.join("sensitivity_label_noise_swimmer.png"));
    assert!(w >= 600 && h >= 380, "{w}×{h}");
    assert!(colours > 20 && ink > 0.02, "{colours} colours, {ink} ink");

    // with --include-oracle the oracle run is a group of its own
    let with = tmp.path().join("with-oracle");
    let out = report(&[
        &runs,
        Path::new("--out"),
        &with,
        Path::new("--include-oracle"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = csv(&with.join("table.csv"));
    assert_eq!(table.len(), 4);
    assert_eq!(col(&table, &table[3], "method"), "oracle");

    // a run whose timings.csv has no CPU times (written before the CPU clock) still reports:
    // its group's times, no CPU share
    let t = a0.join("timings.csv");
    let old: String = std::fs::read_to_string(&t)
        .unwrap()
        .lines()
        .map(|l| l.split(',').take(3).collect::<Vec<_>>().join(",") + "\n")
        .collect();
    std::fs::write(&t, old).unwrap();
    let older = tmp.path().join("older");
    let out = report(&[&runs, Path::new("--out"), &older]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let md = std::fs::read_to_string(older.join("report.md")).unwrap();
    let row = md
        .lines()
        .find(|l| l.starts_with("| G1 | swimmer | ConTraIRL | preset |"))
        .unwrap();
    assert!(row.contains(" | n/a | "), "{row}");
}

/// `report --fill DOC`: a block naming `runs` gets their swimmer table; `--check` passes on
/// the filled document, and fails once a figure in the block is edited by hand.
fn fill_reproduces_the_table_and_catches_an_edited_figure(tmp: &Path, runs: &Path) {
    let doc = tmp.join("results.md");
    let marker = format!("<!-- report: {} | env swimmer -->", runs.display());
    std::fs::write(
        &doc,
        format!("# Results\n\n{marker}\nstale\n<!-- end report -->\nprose\n"),
    )
    .unwrap();
    let fill = |check: bool| {
        let mut c = Command::new(BIN);
        c.args(["report", "--fill"]).arg(&doc);
        if check {
            c.arg("--check");
        }
        c.output().unwrap()
    };
    let stale = fill(true);
    assert!(!stale.status.success());
    let err = String::from_utf8_lossy(&stale.stderr);
    assert!(
        err.contains("lines 3 differ") && err.contains("report --fill"),
        "{err}"
    );
    let out = fill(false);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&doc).unwrap();
    assert!(
        text.starts_with(&format!("# Results\n\n{marker}\n| group | method |")),
        "{text}"
    );
    assert!(
        text.contains("| G1 | ConTraIRL | preset |")
            && text.ends_with("<!-- end report -->\nprose\n"),
        "{text}"
    );
    assert!(!text.contains("stale"), "{text}");
    assert!(fill(true).status.success());
    // a figure edited by hand: the first score cell of G1's row
    let row = text.lines().find(|l| l.starts_with("| G1 |")).unwrap();
    let cell = row.split(" | ").nth(4).unwrap();
    let edited = text.replacen(row, &row.replacen(cell, "9.999", 1), 1);
    assert_ne!(edited, text);
    std::fs::write(&doc, edited).unwrap();
    assert!(!fill(true).status.success());
}

#[test]
fn bad_input_is_one_error_line() {
    let tmp = tempfile::tempdir().unwrap();
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(empty.join("sub")).unwrap();
    let file = tmp.path().join("file.txt");
    std::fs::write(&file, "x").unwrap();
    let out_dir = tmp.path().join("out");
    for (input, expect) in [
        (empty.clone(), "holds no run directories"),
        (file.clone(), "not a directory"),
        (tmp.path().join("missing"), "no such directory"),
    ] {
        let out = report(&[&input, Path::new("--out"), &out_dir]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{input:?}");
        assert!(
            err.starts_with("error: ") && err.contains(expect) && err.lines().count() == 1,
            "{input:?}: {err}"
        );
        assert!(!out_dir.exists(), "nothing written");
    }
    // a config that does not parse names the file
    let broken = tmp.path().join("broken");
    std::fs::create_dir_all(&broken).unwrap();
    std::fs::write(
        broken.join("run.toml"),
        "env = \"swimmer\"\ndemos = \"d\"\n",
    )
    .unwrap();
    std::fs::write(broken.join("config.toml"), "[run]\n").unwrap();
    let out = report(&[&broken, Path::new("--out"), &out_dir]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("config.toml") && err.lines().count() == 1,
        "{err}"
    );
    // no directory at all: clap's usage error
    let out = Command::new(BIN)
        .args(["report", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p: PathBuf = e.unwrap().path();
        let dest = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &dest);
        } else {
            std::fs::copy(&p, &dest).unwrap();
        }
    }
}
