//! `contrairl-gpu sweep` over tiny real CPU runs on the shipped Swimmer demos: a grid expands
//! to named run directories that train to the end; a sweep killed mid-run (kill -9 of it and
//! its runs) is finished by the same command with no run lost or repeated; a changed grid
//! cannot pass off an old run as one of its points; a failing run is reported, recorded and
//! retried; the Slurm array script runs a task as Slurm would; bad input is one `error:` line.
//! (The same sweep under a real Slurm: `scripts/slurm-test.sh`.)

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use contrairl_gpu::irl::eval::metrics::read_rows;
use contrairl_gpu::sweep::plan::{run_state, RunState};

use crate::common::{demos, BIN};

/// A grid of tiny Swimmer runs (`epochs` each) over `seeds`, plus `extra` lines in [set].
fn grid(dir: &Path, epochs: usize, seeds: &str, extra: &str) -> PathBuf {
    let text = format!(
        r#"[base]
env = "swimmer"
demos = "{}"
device = "cpu"
[set]
run.epochs = {epochs}
run.eval_episodes = 1
run.score_epochs = 1
encoder.batch = 96
encoder.updates_per_epoch = 4
policy.updates_per_epoch = 20
policy.learning_starts = 40
policy.batch_size = 32
policy.hidden = [16, 16]
{extra}
[axes]
seed = [{seeds}]
"#,
        demos().display()
    );
    let path = dir.join("grid.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn sweep(args: &[&str]) -> Output {
    Command::new(BIN).arg("sweep").args(args).output().unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Epochs in a run's metrics, each listed once per context.
fn epochs_in(run: &Path) -> Vec<usize> {
    let mut e: Vec<usize> = read_rows(&run.join("metrics.jsonl"))
        .unwrap()
        .iter()
        .map(|r| r.epoch)
        .collect();
    e.dedup();
    e
}

/// `== sweep:` lines of a run's log (one per start or resume).
fn starts(out: &Path, name: &str) -> Vec<String> {
    std::fs::read_to_string(out.join(format!("sweep/logs/{name}.log")))
        .unwrap_or_default()
        .lines()
        .filter(|l| l.starts_with("== sweep:") || l.starts_with("== slurm"))
        .map(String::from)
        .collect()
}

#[test]
fn a_killed_sweep_is_finished_by_the_same_command_with_no_run_lost_or_repeated() {
    let tmp = tempfile::tempdir().unwrap();
    let g = grid(tmp.path(), 4, "0, 1, 2", "");
    let out = tmp.path().join("out");
    // one run at a time, in its own process group so the kill takes the runs with it
    let mut child = Command::new(BIN)
        .args(["sweep", "--grid", s(&g), "--out", s(&out), "--jobs", "1"])
        .args(["--threads", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .process_group(0)
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    // kill -9 once seed-0 is done and seed-1 is part-way
    loop {
        let first = run_state(&out.join("seed-0"), 4).unwrap();
        let second = run_state(&out.join("seed-1"), 4).unwrap();
        if first.is_done() && (1..4).contains(&second.epochs_done()) {
            break;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the sweep ended before it could be interrupted: {first:?} {second:?}"
        );
        assert!(t0.elapsed() < Duration::from_secs(600), "no progress");
        std::thread::sleep(Duration::from_millis(20));
    }
    let killed = Command::new("kill")
        .args(["-9", "--", &format!("-{}", child.id())])
        .status()
        .unwrap();
    assert!(killed.success());
    child.wait().unwrap();
    let first_metrics = std::fs::read(out.join("seed-0/metrics.jsonl")).unwrap();
    // the killed run lets go of its lock as the kernel tears it down
    let partial = loop {
        match run_state(&out.join("seed-1"), 4).unwrap() {
            RunState::Running { .. } if t0.elapsed() < Duration::from_secs(600) => {
                std::thread::sleep(Duration::from_millis(20))
            }
            st => break st,
        }
    };
    assert!(
        matches!(partial, RunState::Partial { done } if (1..4).contains(&done)),
        "{partial:?}"
    );
    let status = text(&sweep(&["--status", s(&out)]));
    assert!(status.contains("1 done"), "{status}");
    assert!(status.contains("| seed-1 | stopped |"), "{status}");
    assert!(
        status.contains("| seed-2 | not started | 0/4 |"),
        "{status}"
    );

    let o = sweep(&["--grid", s(&g), "--out", s(&out), "--jobs", "1"]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("2 finished now, 1 done before"), "{t}");
    for name in ["seed-0", "seed-1", "seed-2"] {
        assert!(run_state(&out.join(name), 4).unwrap().is_done(), "{name}");
        assert_eq!(epochs_in(&out.join(name)), [1, 2, 3, 4], "{name}");
    }
    // seed-0 was not touched again, seed-1 resumed once, seed-2 started once
    assert_eq!(starts(&out, "seed-0").len(), 1);
    assert_eq!(
        std::fs::read(out.join("seed-0/metrics.jsonl")).unwrap(),
        first_metrics
    );
    let s1 = starts(&out, "seed-1");
    assert_eq!(s1.len(), 2, "{s1:?}");
    assert!(s1[1].contains("--resume"), "{s1:?}");
    assert_eq!(starts(&out, "seed-2").len(), 1);

    // again: nothing left to do
    let t = text(&sweep(&["--grid", s(&g), "--out", s(&out)]));
    assert!(t.contains("0 finished now, 3 done before"), "{t}");
    // a longer grid extends the runs it has
    let g5 = grid(tmp.path(), 5, "0", "");
    let o = sweep(&["--grid", s(&g5), "--out", s(&out)]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(epochs_in(&out.join("seed-0")), [1, 2, 3, 4, 5]);
    // a grid that changes a run's config is refused, naming the key
    let changed = grid(tmp.path(), 5, "0", "encoder.weight_decay = 0.5");
    let o = sweep(&["--grid", s(&changed), "--out", s(&out), "--dry-run"]);
    let t = text(&o);
    assert!(!o.status.success());
    assert!(t.contains("is not this grid point"), "{t}");
    assert!(t.contains("encoder.weight_decay"), "{t}");
}

#[test]
fn a_run_another_process_takes_while_the_sweep_runs_is_left_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let g = grid(tmp.path(), 2, "0, 1", "");
    let out = tmp.path().join("out");
    let child = Command::new(BIN)
        .args(["sweep", "--grid", s(&g), "--out", s(&out), "--jobs", "1"])
        .args(["--threads", "1"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // once seed-0 is under way, this process takes seed-1's lock, as another sweep would
    let t0 = Instant::now();
    while run_state(&out.join("seed-0"), 2).unwrap() == RunState::NotStarted {
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "seed-0 never started"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    std::fs::create_dir_all(out.join("seed-1")).unwrap();
    let lock = contrairl_gpu::irl::run::lock::RunLock::acquire(&out.join("seed-1")).unwrap();
    let o = child.wait_with_output().unwrap();
    drop(lock);
    let t = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{t}");
    assert!(
        t.contains("seed-1: in use by another process, left alone"),
        "{t}"
    );
    assert!(
        t.contains("1 finished now, 0 done before, 1 busy elsewhere, 0 failed"),
        "{t}"
    );
    assert!(!out.join("sweep/failed/seed-1").exists());
}

#[test]
fn a_failing_run_is_reported_recorded_and_retried() {
    let tmp = tempfile::tempdir().unwrap();
    let g = grid(tmp.path(), 1, "0", "");
    let text_of = std::fs::read_to_string(&g).unwrap();
    let broken = tmp.path().join("broken.toml");
    std::fs::write(
        &broken,
        text_of.replace(&demos().display().to_string(), "/nonexistent/demos"),
    )
    .unwrap();
    let out = tmp.path().join("out");
    let o = sweep(&["--grid", s(&broken), "--out", s(&out)]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("FAILED seed-0"), "{t}");
    assert!(
        t.contains("/nonexistent/demos"),
        "the log's last lines are shown: {t}"
    );
    let st = text(&sweep(&["--status", s(&out)]));
    assert!(st.contains("| seed-0 | failed |"), "{st}");
    assert!(out.join("sweep/failed/seed-0").exists());
    assert!(
        !out.join("seed-0/run.toml").exists(),
        "train cleans up a run that failed before its first checkpoint"
    );
    // the fixed grid runs it and clears the record
    let o = sweep(&["--grid", s(&g), "--out", s(&out)]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!out.join("sweep/failed/seed-0").exists());
    let st = text(&sweep(&["--status", s(&out)]));
    assert!(st.contains("| seed-0 | done | 1/1 |"), "{st}");
}

#[test]
fn the_slurm_array_script_runs_a_task_as_slurm_would() {
    let tmp = tempfile::tempdir().unwrap();
    let g = grid(tmp.path(), 1, "0, 1", "");
    let out = tmp.path().join("out");
    let o = sweep(&["--grid", s(&g), "--out", s(&out), "--slurm", "--no-submit"]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(
        t.contains("task 0: seed-0") && t.contains("task 1: seed-1"),
        "{t}"
    );
    let script = out.join("sweep/slurm.sh");
    let body = std::fs::read_to_string(&script).unwrap();
    assert!(body.contains("#SBATCH --cpus-per-task=1"), "{body}");
    assert!(Command::new("bash")
        .arg("-n")
        .arg(&script)
        .status()
        .unwrap()
        .success());
    // task 1 as Slurm would start it; task 0 is left for the local executor
    let o = Command::new("bash")
        .arg(&script)
        .env("SLURM_ARRAY_TASK_ID", "1")
        .env("SLURM_ARRAY_JOB_ID", "77")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(run_state(&out.join("seed-1"), 1).unwrap().is_done());
    assert!(starts(&out, "seed-1")[0].contains("slurm job 77 task 1"));
    // a task number the script does not have fails, saying so
    let o = Command::new("bash")
        .arg(&script)
        .env("SLURM_ARRAY_TASK_ID", "5")
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(text(&o).contains("no run for array task 5"));
    // the local executor finishes the rest; a new script holds nothing done
    let o = sweep(&["--grid", s(&g), "--out", s(&out)]);
    assert!(
        text(&o).contains("1 finished now, 1 done before"),
        "{}",
        text(&o)
    );
    let t = text(&sweep(&[
        "--grid",
        s(&g),
        "--out",
        s(&out),
        "--slurm",
        "--no-submit",
    ]));
    assert!(t.contains("nothing to submit"), "{t}");
}

#[test]
fn bad_input_is_one_error_line() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let check = |o: Output, want: &str| {
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(!o.status.success(), "accepted; wanted {want}");
        assert!(err.contains(want), "wanted `{want}` in: {err}");
        assert_eq!(
            err.lines().filter(|l| !l.trim().is_empty()).count(),
            1,
            "{err}"
        );
    };
    check(
        sweep(&["--grid", "/no/such/grid.toml", "--out", s(&out)]),
        "cannot read the grid /no/such/grid.toml",
    );
    let g = tmp.path().join("bad.toml");
    std::fs::write(&g, "[axes]\nsed = [0, 1]\n").unwrap();
    check(
        sweep(&["--grid", s(&g), "--out", s(&out)]),
        "unknown axis `sed`",
    );
    let g = grid(tmp.path(), 1, "0", "");
    check(
        sweep(&[
            "--grid",
            s(&g),
            "--out",
            s(&out),
            "--jobs",
            "1000",
            "--threads",
            "1",
        ]),
        "lower --jobs or --threads",
    );
    check(sweep(&["--status", s(tmp.path())]), "not a sweep directory");
    check(
        sweep(&["--grid", s(&g), "--out", s(&out), "--only", "seed-7"]),
        "--only `seed-7` matches none of the grid's 1 runs (seed-0)",
    );
    assert!(
        !out.join("seed-0").exists() && !out.join("sweep").exists(),
        "nothing was planned or trained by a refused command"
    );
}

#[test]
fn by_default_runs_fill_the_cores_and_never_outnumber_the_runs_left() {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let tmp = tempfile::tempdir().unwrap();
    let g = grid(tmp.path(), 1, "0, 1, 2", "");
    let out = tmp.path().join("out");
    let layout = |o: &Output| {
        let t = text(o);
        assert!(o.status.success(), "{t}");
        let line = t
            .lines()
            .find(|l| l.contains("at a time"))
            .unwrap()
            .to_string();
        line.rsplit("; ").next().unwrap().to_string()
    };
    // one run left: it gets every core
    let one = sweep(&["--grid", s(&g), "--out", s(&out), "--only", "seed-0"]);
    assert_eq!(layout(&one), format!("1 at a time, {cores} threads each"));
    // two left: one per core, up to two
    let jobs = cores.min(2);
    let two = sweep(&["--grid", s(&g), "--out", s(&out)]);
    assert_eq!(
        layout(&two),
        format!("{jobs} at a time, {} threads each", cores / jobs)
    );
}

#[test]
fn two_sweeps_planning_one_directory_at_once_both_succeed() {
    // two sweeps with disjoint --only may start together on one directory; both write the
    // whole plan, through the same temporary names
    let dir = tempfile::tempdir().unwrap();
    let g = grid(dir.path(), 1, "0, 1, 2, 3, 4, 5, 6, 7", "");
    let out = dir.path().join("sweep");
    for round in 0..6 {
        let both: Vec<_> = ["seed-0,seed-1,seed-2,seed-3", "seed-4,seed-5,seed-6,seed-7"]
            .iter()
            .map(|only| {
                Command::new(BIN)
                    .args(["sweep", "--dry-run", "--grid", s(&g), "--out", s(&out)])
                    .args(["--only", only])
                    .stdout(Stdio::piped())
                    .stderr(Stdio::piped())
                    .spawn()
                    .unwrap()
            })
            .collect();
        for child in both {
            let o = child.wait_with_output().unwrap();
            assert!(o.status.success(), "round {round}: {}", text(&o));
        }
    }
}

#[test]
fn only_runs_the_grid_points_it_names_and_the_rest_stay_planned() {
    let tmp = tempfile::tempdir().unwrap();
    let g = grid(tmp.path(), 1, "0, 1, 2", "");
    let out = tmp.path().join("out");
    let o = sweep(&["--grid", s(&g), "--out", s(&out), "--only", "seed-2,seed-0"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("2 finished now"), "{}", text(&o));
    let epochs = |seed: usize| run_state(&out.join(format!("seed-{seed}")), 1).unwrap();
    assert_eq!(epochs(0), RunState::Done { done: 1 });
    assert_eq!(epochs(1), RunState::NotStarted);
    assert_eq!(epochs(2), RunState::Done { done: 1 });
    // the whole grid is planned: --status sees all three, or those --only names
    let t = text(&sweep(&["--status", s(&out)]));
    assert!(
        t.contains("3 runs — 2 done, 0 running, 0 stopped (resumable), 1 not started"),
        "{t}"
    );
    // each finished run shows its pace; seed-1 borrows its other seeds' (≈), and the time
    // left is that pace times its one epoch
    assert!(t.contains("time left: "), "{t}");
    let row = t.lines().find(|l| l.starts_with("| seed-1 |")).unwrap();
    let cells: Vec<&str> = row.split('|').map(str::trim).collect();
    assert!(
        cells[4].starts_with('≈') && cells[5].starts_with('≈'),
        "{row}"
    );
    let pace: f64 = cells[4].trim_start_matches('≈').parse().unwrap();
    assert!(pace > 0.0, "{row}");
    let t = text(&sweep(&["--status", s(&out), "--only", "seed-1"]));
    assert!(
        t.contains("1 runs — 0 done") && !t.contains("| seed-0 |"),
        "{t}"
    );
    // the rest, by the same grid without --only
    let o = sweep(&["--grid", s(&g), "--out", s(&out)]);
    assert!(
        text(&o).contains("1 finished now, 2 done before"),
        "{}",
        text(&o)
    );
}
