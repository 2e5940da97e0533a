//! Reproducibility and crash safety (README "Reproducibility"): the same config and seed give
//! the same run bit for bit while busy threads compete for the cores, and with another
//! thread count; `kill -9` at three moments (before the first checkpoint, after the first
//! epoch, in the middle of a checkpoint write) followed by `--resume` reaches the
//! uninterrupted result; corrupt checkpoints and bad configs are one clear error line and
//! leave nothing that blocks the next run.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use contrairl_gpu::data::checkpoint::Checkpoint;
use contrairl_gpu::engine::testing::CpuHog;
use contrairl_gpu::engine::CpuBackend;
use contrairl_gpu::irl::config::TrainConfig;
use contrairl_gpu::irl::method::Method;
use contrairl_gpu::irl::run::{train_new, Quiet};

use crate::common::{config, demos, rows_without_wall, spec, tensors_equal, BIN};

/// Big enough that every parallel reduction of the CPU backend splits into several chunks
/// (pairwise: 128 row tasks; gathered layer: 1024 rows), small enough for the debug profile.
const SMALL: &str = r#"
[run]
epochs = 2
eval_episodes = 1
[encoder]
batch = 512
updates_per_epoch = 3
[policy]
updates_per_epoch = 50
learning_starts = 25
batch_size = 64
hidden = [32, 32]
"#;

fn small() -> TrainConfig {
    config(SMALL)
}

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

fn assert_same_run(a: &Path, b: &Path) {
    tensors_equal(
        &a.join("checkpoints/state.safetensors"),
        &b.join("checkpoints/state.safetensors"),
    );
    tensors_equal(
        &a.join("checkpoints/reward.safetensors"),
        &b.join("checkpoints/reward.safetensors"),
    );
    let (ra, rb) = (rows_without_wall(a), rows_without_wall(b));
    assert!(!ra.is_empty());
    for (x, y) in ra.iter().zip(&rb) {
        assert_eq!(x, y, "metrics rows differ");
    }
    assert_eq!(ra.len(), rb.len());
}

/// Two identical trainings under load (busy threads on every core) and a third with one
/// thread instead of two: the same checkpoints and metrics, bit for bit.
#[test]
fn training_is_identical_under_load_and_with_another_thread_count() {
    let spec = spec(Method::Contrairl);
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, threads: usize| {
        let out = dir.path().join(name);
        in_pool(threads, || {
            train_new(&CpuBackend::new(), &out, &spec, &small(), &mut Quiet).unwrap()
        });
        out
    };
    let (a, b) = {
        let _hog = CpuHog::start(2);
        (run("a", 2), run("b", 2))
    };
    assert_same_run(&a, &b);
    let c = run("c", 1);
    assert_same_run(&a, &c);
    // the final reward probe too (its random episodes draw from per-episode RNGs)
    let probe = |d: &Path| std::fs::read(d.join("probe.jsonl")).unwrap();
    assert!(
        probe(&a) == probe(&b) && probe(&a) == probe(&c),
        "probe.jsonl differs"
    );
}

/// `run.relabel_cache` (each drawn transition's reward computed once per epoch) gives the
/// run that relabelling every batch in full gives, bit for bit: ConTraIRL, ConTraIRL with a
/// replay of 150 that wraps within each epoch (slots reused by newer transitions), TraIRL.
#[test]
fn relabel_cache_gives_the_run_of_relabelling_every_batch() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, method: Method, text: &str, cache: bool| {
        let out = dir.path().join(name);
        let mut c = config(text);
        c.run.relabel_cache = cache;
        in_pool(2, || {
            train_new(&CpuBackend::new(), &out, &spec(method), &c, &mut Quiet).unwrap()
        });
        out
    };
    let (a, b) = (
        run("every", Method::Contrairl, SMALL, false),
        run("cached", Method::Contrairl, SMALL, true),
    );
    assert_same_run(&a, &b);
    let wraps = format!("{SMALL}buffer_size = 150\n");
    let (a, b) = (
        run("w-every", Method::Contrairl, &wraps, false),
        run("w-cached", Method::Contrairl, &wraps, true),
    );
    assert_same_run(&a, &b);
    let (a, b) = (
        run("t-every", Method::Trairl, SMALL, false),
        run("t-cached", Method::Trairl, SMALL, true),
    );
    assert_same_run(&a, &b);
}

fn small_config_file(dir: &Path) -> PathBuf {
    let p = dir.join("small.toml");
    std::fs::write(&p, SMALL).unwrap();
    p
}

fn train_cmd(config: &Path, out: &Path) -> Command {
    let mut c = Command::new(BIN);
    c.args([
        "train",
        "--env",
        "swimmer",
        "--device",
        "cpu",
        "--threads",
        "2",
    ])
    .arg("--demos")
    .arg(demos())
    .arg("--config")
    .arg(config)
    .arg("--out")
    .arg(out)
    .env("XDG_RUNTIME_DIR", "/tmp");
    c
}

fn resume_cmd(out: &Path) -> Command {
    let mut c = Command::new(BIN);
    c.args(["train", "--device", "cpu", "--threads", "2", "--resume"])
        .arg(out)
        .env("XDG_RUNTIME_DIR", "/tmp");
    c
}

fn finish(mut c: Command) -> (i32, String) {
    let o = c.output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Starts a training with slow writes (each file write pauses half-way) and kills it with
/// SIGKILL as soon as `ready` says so.
fn kill_when(config: &Path, out: &Path, ready: impl Fn(&Path) -> bool) {
    let mut child: Child = train_cmd(config, out)
        .env("CONTRAIRL_TEST_SLOW_WRITE_MS", "400")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !ready(out) {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before the kill point");
        }
        assert!(
            start.elapsed() < Duration::from_secs(600),
            "kill point never reached"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
}

/// When to kill a run, read off its directory.
type KillPoint = dyn Fn(&Path) -> bool;

fn epochs_done(out: &Path) -> Option<usize> {
    let path = out.join("checkpoints/state.safetensors");
    let ck = Checkpoint::load(&path).ok()?;
    ck.get_meta("epoch").ok()?.parse().ok()
}

#[test]
fn kill_9_at_three_moments_then_resume_gives_the_uninterrupted_run() {
    let dir = tempfile::tempdir().unwrap();
    let config = small_config_file(dir.path());
    let reference = dir.path().join("reference");
    let (code, err) = finish(train_cmd(&config, &reference));
    assert_eq!(code, 0, "{err}");
    let state_partial = "checkpoints/state.safetensors.partial";
    let moments: [(&str, Box<KillPoint>); 3] = [
        // the run directory exists, no checkpoint yet
        (
            "before-first-checkpoint",
            Box::new(|o: &Path| o.join("run.toml").exists()),
        ),
        // epoch 1 committed, epoch 2 in progress
        (
            "after-epoch-1",
            Box::new(|o: &Path| epochs_done(o) == Some(1)),
        ),
        // epoch 1 committed, epoch 2's state half written
        (
            "mid-checkpoint",
            Box::new(move |o: &Path| epochs_done(o) == Some(1) && o.join(state_partial).exists()),
        ),
    ];
    for (name, ready) in moments {
        let out = dir.path().join(name);
        kill_when(&config, &out, ready);
        if name == "mid-checkpoint" {
            assert!(out.join(state_partial).exists(), "not killed mid-write");
        }
        let (code, err) = finish(resume_cmd(&out));
        assert_eq!(code, 0, "{name}: {err}");
        assert_same_run(&reference, &out);
    }
}

#[test]
fn corrupt_checkpoints_and_bad_configs_are_clear_errors_and_leave_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // bad values are refused before anything is written
    for (text, says) in [
        ("[encoder]\nlr = nan\n", "encoder.lr"),
        ("[run]\nreward = \"grond-truth\"\n", "grond-truth"),
    ] {
        let bad = d.join("bad.toml");
        std::fs::write(&bad, text).unwrap();
        let out = d.join("bad-run");
        let (code, err) = finish(train_cmd(&bad, &out));
        assert_eq!(code, 2, "{err}");
        assert!(err.starts_with("error:") && err.contains(says), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
        assert!(!out.exists(), "{text}: left {}", out.display());
    }
    // a run that fails before its first checkpoint removes what it wrote: here the first
    // checkpoint cannot be written (a directory stands where the reward file goes)
    let config = small_config_file(d);
    let out = d.join("blocked");
    std::fs::create_dir_all(out.join("checkpoints/reward.safetensors")).unwrap();
    let (code, err) = finish(train_cmd(&config, &out));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("removed what it wrote"), "{err}");
    assert!(!out.join("run.toml").exists() && !out.join("checkpoints").exists());
    let mut one = std::fs::read_to_string(&config).unwrap();
    one = one.replace("epochs = 2", "epochs = 1");
    std::fs::write(&config, one).unwrap();
    let (code, err) = finish(train_cmd(&config, &out));
    assert_eq!(code, 0, "the same command must run again: {err}");
    // a truncated and a bit-flipped state: one clear line naming the file
    let state = out.join("checkpoints/state.safetensors");
    let bytes = std::fs::read(&state).unwrap();
    for (what, damaged, says) in [
        (
            "truncated",
            bytes[..bytes.len() * 2 / 3].to_vec(),
            "not a valid safetensors",
        ),
        (
            "flipped",
            {
                let mut b = bytes.clone();
                let i = b.len() - 100;
                b[i] ^= 0x40;
                b
            },
            "checksum mismatch",
        ),
    ] {
        std::fs::write(&state, &damaged).unwrap();
        let (code, err) = finish(resume_cmd(&out));
        assert_eq!(code, 2, "{what}: {err}");
        // the one error line comes last; before it only the demo-outlier warnings of the
        // shipped Swimmer demos (swimmer/joint-2/forward) may stand
        let (error, before) = err
            .trim_end()
            .lines()
            .collect::<Vec<_>>()
            .split_last()
            .map(|(e, b)| (e.to_string(), b.to_vec()))
            .unwrap();
        assert!(
            error.starts_with("error:")
                && error.contains("state.safetensors")
                && error.contains(says),
            "{what}: {err}"
        );
        assert!(
            before
                .iter()
                .all(|l| l.contains("WARN") && l.contains("from the set's median")),
            "{what}: {err}"
        );
    }
}

/// `expert --algo ars|sac` twice under load: the same demo files and policy checkpoints, byte
/// for byte.
#[test]
fn experts_are_identical_under_load() {
    let dir = tempfile::tempdir().unwrap();
    let _hog = CpuHog::start(2);
    for (algo, steps) in [("ars", "24000"), ("sac", "1200")] {
        let run = |name: &str| {
            let out = dir.path().join(format!("{algo}-{name}"));
            let o = Command::new(BIN)
                .args([
                    "expert", "--env", "swimmer", "--algo", algo, "--steps", steps,
                ])
                .args([
                    "--contexts",
                    "swimmer/joint-1/forward",
                    "--demo-episodes",
                    "2",
                ])
                .args(["--sac-hidden", "32,32", "--sac-batch", "64"])
                .arg("--out")
                .arg(&out)
                .env("XDG_RUNTIME_DIR", "/tmp")
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            out
        };
        let (a, b) = (run("a"), run("b"));
        for f in ["forward.npz", "forward.policy.safetensors"] {
            let (x, y) = (a.join("joint-1").join(f), b.join("joint-1").join(f));
            assert!(
                std::fs::read(&x).unwrap() == std::fs::read(&y).unwrap(),
                "{algo}: {f} differs between two identical runs"
            );
        }
    }
}
