//! `reward-check` inspection after a tiny CPU run on the shipped Swimmer demos: the
//! reward-by-phase and preference CSVs have the right shapes and data in every cell, the
//! markdown and the PNG heat maps are written (and decode), `--out` and `--phase-bins` are
//! honoured, the learning curve under the final reward replays the recorded returns, the
//! latent maps cover both spaces and every context, and a run without checkpoints is one
//! clear `error:` line.

use std::path::Path;
use std::process::{Command, Output};

use contrairl_gpu::engine::CpuBackend;
use contrairl_gpu::irl::config::TrainConfig;
use contrairl_gpu::irl::eval::metrics::read_rows;
use contrairl_gpu::irl::method::Method;
use contrairl_gpu::irl::run::{train_new, Quiet};

use crate::common::{config, png_pixels, spec, tiny, BIN};

/// Contexts of the built-in Swimmer table.
const M: usize = 6;

fn tiny_config() -> TrainConfig {
    config(&tiny("epochs = 3\n"))
}

/// `reward-check ARGS` plus `--flag PATH` pairs.
fn reward_check(args: &[&str], paths: &[(&str, &Path)]) -> Output {
    let mut cmd = Command::new(BIN);
    cmd.arg("reward-check").args(args);
    for (flag, path) in paths {
        cmd.arg(flag).arg(path);
    }
    cmd.output().unwrap()
}

fn csv(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

/// Decodes a PNG fully; `(width, height, distinct RGB colours)`.
fn decode_png(path: &Path) -> (u32, u32, usize) {
    let bytes = std::fs::read(path).unwrap();
    assert!(
        bytes.len() > 5_000,
        "{}: {} bytes",
        path.display(),
        bytes.len()
    );
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    let (width, height, pixels) = png_pixels(path);
    let colours: std::collections::HashSet<[u8; 3]> = pixels.into_iter().collect();
    (width, height, colours.len())
}

fn check_phase_csv(path: &Path, bins: usize) {
    let rows = csv(path);
    assert_eq!(
        rows[0].join(","),
        "context,split,behaviour,phase_bin,phase_lo,phase_hi,mean_reward,count"
    );
    assert_eq!(rows.len(), 1 + M * 3 * bins, "context × behaviour × bin");
    for r in &rows[1..] {
        assert_eq!(r.len(), 8, "{r:?}");
        // Swimmer never terminates: every episode covers all of ψ ∈ (0, 1]
        let count: usize = r[7].parse().unwrap();
        assert!(count > 0, "an empty bin: {r:?}");
        assert!(r[6].parse::<f64>().unwrap().is_finite(), "{r:?}");
    }
    let cells: std::collections::HashSet<(&str, &str, &str)> = rows[1..]
        .iter()
        .map(|r| (r[0].as_str(), r[2].as_str(), r[3].as_str()))
        .collect();
    assert_eq!(cells.len(), M * 3 * bins, "each cell once");
    let last = format!("{}", bins - 1);
    assert!(
        rows.iter().any(|r| r[3] == last && r[5] == "1"),
        "bins end at ψ = 1"
    );
}

fn check_preference_csv(path: &Path) {
    let rows = csv(path);
    assert_eq!(rows.len(), 1 + M, "one row per reward");
    assert_eq!(rows[0].len(), 2 + M + 1, "{:?}", rows[0]);
    let names = &rows[0][2..2 + M];
    for (r, row) in rows[1..].iter().enumerate() {
        assert_eq!(row.len(), 2 + M + 1, "{row:?}");
        assert_eq!(&row[0], &names[r], "rows and columns in the same order");
        for v in &row[2..2 + M] {
            assert!(v.parse::<f64>().unwrap().is_finite(), "{row:?}");
        }
        assert!(names.contains(&row[2 + M]), "winner {row:?}");
    }
}

/// The latent maps' points: every space over the same expert states, every context there,
/// finite coordinates and phases in [0, 1].
fn check_latent_csv(path: &Path) {
    let rows = csv(path);
    assert_eq!(rows[0].join(","), "space,context,dynamics,goal,phase,x,y");
    let mut per_space = std::collections::BTreeMap::<String, usize>::new();
    let mut contexts = std::collections::BTreeSet::new();
    for r in &rows[1..] {
        *per_space.entry(r[0].clone()).or_default() += 1;
        contexts.insert(r[1].clone());
        let phase: f64 = r[4].parse().unwrap();
        assert!((0.0..=1.0).contains(&phase), "{r:?}");
        assert!(
            r[5].parse::<f64>().unwrap().is_finite() && r[6].parse::<f64>().unwrap().is_finite()
        );
    }
    let counts: Vec<usize> = per_space.values().copied().collect();
    // the quick preset's three: Φ_d, Φ_g and the joint space's Φ_dg
    let names: Vec<&str> = per_space.keys().map(|k| k.as_str()).collect();
    assert_eq!(names, ["Φ_d", "Φ_dg", "Φ_g"], "{per_space:?}");
    assert!(counts.iter().all(|&c| c == counts[0]), "{per_space:?}");
    assert_eq!(contexts.len(), M, "{contexts:?}");
}

#[test]
fn reward_check_writes_the_inspection() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    train_new(
        &CpuBackend::new(),
        &run,
        &spec(Method::Contrairl),
        &tiny_config(),
        &mut Quiet,
    )
    .unwrap();
    let out = reward_check(
        &[
            "--episodes",
            "1",
            "--phase-bins",
            "5",
            "--slope-episodes",
            "1",
            "--slope-levels",
            "0,0.5,1",
        ],
        &[("--run", &run)],
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for s in [
        "Reward probe",
        "Learned reward by phase",
        "Cross-context preference",
        "Diagonal wins in ",
        &format!(" of {M} rows."),
        "reward_by_phase_expert.png",
        "| p = 0 | p = 0.5 | p = 1 |",
        "Monotone in ",
        "slope.csv",
        "Learning curve under the final reward (epochs 1–3)",
        "hindsight.csv",
        "The learned reward on the learner's replay",
        "replay_fit.csv",
        "What each abstraction encodes",
        "| Φ_d |",
        "| Φ_g |",
        "| Φ_dg |",
        "latent.png",
    ] {
        assert!(text.contains(s), "`{s}` missing:\n{text}");
    }
    let ins = run.join("inspect");
    let slope = csv(&ins.join("slope.csv"));
    assert_eq!(slope.len(), 1 + M * 3, "a row per context and level");
    for r in &slope[1..] {
        assert_eq!(r.len(), 5, "{r:?}");
        assert!(r[3].parse::<f64>().unwrap().is_finite(), "{r:?}");
        assert!(r[4].parse::<f64>().unwrap().is_finite(), "{r:?}");
    }
    // the last checkpoint's replay of every context, scored against its env rewards
    let fit = csv(&ins.join("replay_fit.csv"));
    assert_eq!(fit.len(), 1 + M, "a row per context");
    for r in &fit[1..] {
        assert_eq!(r.len(), 6, "{r:?}");
        let n: usize = r[2].parse().unwrap();
        assert!(n > 0 && n <= 5000, "{r:?}");
        assert!(r[3].parse::<f64>().unwrap().is_finite(), "{r:?}");
        assert!(r[4].parse::<f64>().unwrap().is_finite(), "{r:?}");
        assert!(
            r[5].is_empty() || r[5].parse::<f64>().unwrap().abs() <= 1.0,
            "{r:?}"
        );
    }
    // every epoch's policies replayed: the recorded ground-truth returns exactly, and at the
    // last epoch (whose reward is the final one) the recorded learned returns
    let rows = read_rows(&run.join("metrics.jsonl")).unwrap();
    let curve = csv(&ins.join("hindsight.csv"));
    assert_eq!(curve.len(), 1 + M * 3, "a row per context and epoch");
    for r in &curve[1..] {
        let (epoch, context) = (r[0].parse::<usize>().unwrap(), &r[1]);
        let recorded = rows
            .iter()
            .find(|m| m.epoch == epoch && &m.context == context)
            .unwrap();
        let (gt, learned) = (r[3].parse::<f64>().unwrap(), r[4].parse::<f64>().unwrap());
        assert_eq!(gt, recorded.ground_truth_return, "{r:?}");
        if epoch == 3 {
            assert!(
                (learned - recorded.learned_return).abs()
                    <= 1e-9 * recorded.learned_return.abs().max(1.0),
                "{r:?} vs {}",
                recorded.learned_return
            );
        }
    }
    check_phase_csv(&ins.join("reward_by_phase.csv"), 5);
    check_preference_csv(&ins.join("preference.csv"));
    let md = std::fs::read_to_string(ins.join("inspect.md")).unwrap();
    assert!(
        md.contains("Pearson r") && md.contains("own experts first?"),
        "{md}"
    );
    check_latent_csv(&ins.join("latent.csv"));
    for png in [
        "reward_by_phase_expert.png",
        "reward_by_phase.png",
        "preference.png",
        "latent.png",
    ] {
        let (w, h, colours) = decode_png(&ins.join(png));
        assert!(w > 300 && h > 150, "{png}: {w}×{h}");
        assert!(
            colours > 50,
            "{png}: only {colours} colours (no cells or text?)"
        );
    }
    // elsewhere with the default 10 bins
    let elsewhere = dir.path().join("elsewhere");
    let out = reward_check(
        &["--episodes", "1", "--slope-episodes", "0"],
        &[("--out", &elsewhere), ("--run", &run)],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    check_phase_csv(&elsewhere.join("reward_by_phase.csv"), 10);
    assert!(
        !elsewhere.join("slope.csv").exists(),
        "--slope-episodes 0 skips it"
    );
    assert!(elsewhere.join("latent.png").exists());
    assert!(String::from_utf8_lossy(&out.stdout).contains(&elsewhere.display().to_string()));
    // a level that is not a probability: one error line, nothing written
    let bad = dir.path().join("bad");
    let out = reward_check(
        &["--slope-levels", "0,1.5"],
        &[("--out", &bad), ("--run", &run)],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("1.5") && err.lines().count() == 1,
        "{err}"
    );
    assert!(!bad.exists());
}

/// A run directory whose first epoch never finished: `run.toml` and `config.toml` only.
#[test]
fn a_run_without_checkpoints_is_one_error_line() {
    let dir = tempfile::tempdir().unwrap();
    let bare = dir.path().join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    std::fs::write(
        bare.join("run.toml"),
        toml::to_string(&spec(Method::Contrairl)).unwrap(),
    )
    .unwrap();
    std::fs::write(bare.join("config.toml"), tiny_config().to_toml()).unwrap();
    let out = reward_check(&[], &[("--run", &bare)]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error:") && err.contains("no checkpoints/reward.safetensors"),
        "{err}"
    );
    assert!(!bare.join("inspect").exists(), "nothing written on error");
}
