//! What the integration tests that train tiny runs on the shipped Swimmer demos share: the
//! demos and the run spec, configs over the `quick` preset, the binary and its one-line
//! errors, and bit-for-bit comparisons of checkpoints, metrics and a resumed run; and
//! [`alone`], a test run by itself in a child process of the test binary.

use std::path::{Path, PathBuf};
use std::process::Command;

use contrairl_gpu::data::checkpoint::Checkpoint;
use contrairl_gpu::data::demos::load_dir;
use contrairl_gpu::engine::Backend;
use contrairl_gpu::envs::{ContextTable, EnvKind};
use contrairl_gpu::irl::config::TrainConfig;
use contrairl_gpu::irl::eval::metrics::read_rows;
use contrairl_gpu::irl::method::Method;
use contrairl_gpu::irl::protocol::expert_pool::ExpertPool;
use contrairl_gpu::irl::run::{resume, train_new, Quiet, RunSpec};

/// The `contrairl-gpu` binary cargo built for these tests.
pub const BIN: &str = env!("CARGO_BIN_EXE_contrairl-gpu");

/// The shipped Swimmer demos.
pub fn demos() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/demos/swimmer")
}

/// A run of `method` on the shipped Swimmer demos with the built-in contexts.
pub fn spec(method: Method) -> RunSpec {
    RunSpec {
        method,
        env: "swimmer".into(),
        demos: demos(),
        contexts: None,
        oracle_cache: None,
        demos_sha256: None,
    }
}

/// A tiny run's config text (seconds on the CPU): `run_keys` (e.g. `"epochs = 2\n"`) in its
/// `[run]` table, one evaluation episode, 4 encoder updates, 20 SAC updates of a [16, 16] SAC.
pub fn tiny(run_keys: &str) -> String {
    format!(
        "[run]\n{run_keys}eval_episodes = 1\n[encoder]\nbatch = 96\nupdates_per_epoch = 4\n[policy]\nupdates_per_epoch = 20\nlearning_starts = 40\nbatch_size = 32\nhidden = [16, 16]\n"
    )
}

/// A config file's `text` over the `quick` preset.
pub fn config(text: &str) -> TrainConfig {
    TrainConfig::from_file_over(text, "tiny", "quick").unwrap()
}

/// The Swimmer context table and the expert pool of `config`'s protocol.
pub fn pool(config: &TrainConfig) -> (ContextTable, ExpertPool) {
    let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
    let sets = load_dir(&demos(), &table).unwrap();
    let pool = ExpertPool::build(
        &table,
        &sets,
        config.run.target_states(),
        config.run.source_trajectories,
    )
    .unwrap();
    (table, pool)
}

/// `contrairl-gpu ARGS PATHS`: `(exit code, stdout, stderr)`.
pub fn cli(args: &[&str], paths: &[&Path]) -> (i32, String, String) {
    let out = Command::new(BIN)
        .args(args)
        .args(paths)
        .env("XDG_RUNTIME_DIR", "/tmp")
        .output()
        .unwrap();
    let s = |b: Vec<u8>| String::from_utf8_lossy(&b).into_owned();
    (
        out.status.code().unwrap_or(-1),
        s(out.stdout),
        s(out.stderr),
    )
}

/// A clear error: exit 2 and one `error:` line containing every one of `words`.
pub fn assert_one_line_error((code, _, err): (i32, String, String), words: &[&str]) {
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("error:"), "{err}");
    for w in words {
        assert!(err.contains(w), "{w:?} not in {err}");
    }
}

/// Every tensor of two checkpoints, compared bit for bit.
pub fn tensors_equal(a: &Path, b: &Path) {
    let (x, y) = (Checkpoint::load(a).unwrap(), Checkpoint::load(b).unwrap());
    assert_eq!(
        x.tensors.keys().collect::<Vec<_>>(),
        y.tensors.keys().collect::<Vec<_>>()
    );
    for (k, t) in &x.tensors {
        assert!(
            t.le_bytes() == y.tensors[k].le_bytes(),
            "tensor {k} differs: {} vs {}",
            a.display(),
            b.display()
        );
    }
}

/// A run's metrics rows without the wall-clock column; floats compared through their bits
/// (via their shortest round-trip text, which is exact for f64).
pub fn rows_without_wall(dir: &Path) -> Vec<String> {
    read_rows(&dir.join("metrics.jsonl"))
        .unwrap()
        .into_iter()
        .map(|mut r| {
            r.wall_s = 0.0;
            serde_json::to_string(&r).unwrap()
        })
        .collect()
}

/// Resume equals no interruption, bit for bit: `config` trained for one epoch into `split`,
/// then resumed to `config.run.epochs`, ends with the checkpoints (state and reward) and the
/// metrics rows of the uninterrupted run already in `full`.
pub fn assert_resume_matches<B: Backend>(
    b: &B,
    full: &Path,
    split: &Path,
    spec: &RunSpec,
    config: &TrainConfig,
) {
    let mut first = config.clone();
    first.run.epochs = 1;
    train_new(b, split, spec, &first, &mut Quiet).unwrap();
    resume(b, split, Some(config.run.epochs), &mut Quiet).unwrap();
    for f in ["state", "reward"] {
        tensors_equal(
            &full.join(format!("checkpoints/{f}.safetensors")),
            &split.join(format!("checkpoints/{f}.safetensors")),
        );
    }
    assert_eq!(rows_without_wall(full), rows_without_wall(split));
}

/// One short epoch of `method` on a backend (the software adapter: its kernels with the host
/// pieces between them), from `config` with one epoch of 20 SAC updates: the summary opens
/// with `heading`, one metrics row per context (six), every loss and learned return finite.
pub fn assert_one_short_epoch<B: Backend>(
    b: &B,
    method: Method,
    config: &TrainConfig,
    heading: &str,
) {
    let mut config = config.clone();
    config.run.epochs = 1;
    config.policy.updates_per_epoch = 20;
    config.policy.learning_starts = 40;
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let md = train_new(b, &run, &spec(method), &config, &mut Quiet).unwrap();
    assert!(md.contains(heading), "{md}");
    let rows = read_rows(&run.join("metrics.jsonl")).unwrap();
    assert_eq!(rows.len(), 6);
    assert!(rows
        .iter()
        .all(|r| r.loss_total.is_finite() && r.learned_return.is_finite()));
}

/// What a finished run directory holds, whatever its method: its config and spec, metrics,
/// summary, reward probe, training state, reward and one policy per context.
pub fn assert_run_files(run: &Path) {
    for f in [
        "config.toml",
        "run.toml",
        "metrics.csv",
        "metrics.jsonl",
        "summary.md",
        "probe.jsonl",
        "checkpoints/state.safetensors",
        "checkpoints/reward.safetensors",
        "checkpoints/policies/joint-1/forward.policy.safetensors",
    ] {
        assert!(run.join(f).is_file(), "{f} missing in {}", run.display());
    }
}

/// `contrairl-gpu train --device cpu --method <method> --resume RUN`.
pub fn resume_as(method: Method, run: &Path) -> (i32, String, String) {
    cli(
        &[
            "train",
            "--device",
            "cpu",
            "--method",
            method.key(),
            "--resume",
        ],
        &[run],
    )
}

/// A run directory of `earlier` whose first epoch did not finish (run.toml and config.toml
/// only) is not resumed as `method`: one error line naming both.
pub fn assert_not_resumed_as(earlier: Method, method: Method, config: &TrainConfig) {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(
        run.join("run.toml"),
        toml::to_string(&spec(earlier)).unwrap(),
    )
    .unwrap();
    std::fs::write(run.join("config.toml"), config.to_toml()).unwrap();
    assert_one_line_error(
        resume_as(method, &run),
        &[
            &format!("{} run", earlier.key()),
            &format!("--method {}", method.key()),
        ],
    );
}

/// A finished run of `own` in `full` refuses every other method: `reward-check --method
/// <other>` and `train --resume --method <other>`, each with one error line naming both; and
/// a copy whose run.toml names ConTraIRL while its checkpoints are `own`'s (made in `scratch`)
/// is refused by `reward-check`.
pub fn assert_other_methods_refused(full: &Path, scratch: &Path, own: Method) {
    let others = [
        Method::Contrairl,
        Method::CAirl,
        Method::Trairl,
        Method::Sfm,
    ];
    for other in others.into_iter().filter(|&m| m != own) {
        assert_one_line_error(
            cli(&["reward-check", "--method", other.key(), "--run"], &[full]),
            &[own.key(), other.key()],
        );
        assert_one_line_error(
            resume_as(other, full),
            &[own.key(), &format!("--method {}", other.key())],
        );
    }
    let run_toml = std::fs::read_to_string(full.join("run.toml")).unwrap();
    let written = format!("method = \"{}\"", own.key());
    assert!(run_toml.contains(&written), "{run_toml}");
    let forged = scratch.join("forged");
    std::fs::create_dir_all(forged.join("checkpoints")).unwrap();
    std::fs::write(
        forged.join("run.toml"),
        run_toml.replace(&written, "method = \"contrairl\""),
    )
    .unwrap();
    for f in ["config.toml", "checkpoints/reward.safetensors"] {
        std::fs::copy(full.join(f), forged.join(f)).unwrap();
    }
    assert_one_line_error(
        cli(&["reward-check", "--run"], &[&forged]),
        &[&format!("written by method {}", own.key()), "contrairl"],
    );
}

/// Decodes a PNG fully: `(width, height, RGB of every pixel)`.
pub fn png_pixels(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let bytes = std::fs::read(path).unwrap();
    let mut reader = png::Decoder::new(bytes.as_slice()).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let px = info.color_type.samples();
    let pixels = buf[..info.buffer_size()]
        .chunks_exact(px)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width, info.height, pixels)
}

/// Set in the child process [`alone`] starts: the name of the one test it runs.
const ALONE: &str = "CONTRAIRL_TEST_ALONE";

/// For a test that measures the whole process (its peak resident memory): `true` in a child
/// process of this test binary that runs only `test` (its full name, `module::function`),
/// where the caller then does its work; in the calling process it starts that child, asserts
/// that it ran exactly that one test and that the test passed, and returns `false`.
pub fn alone(test: &str) -> bool {
    if std::env::var_os(ALONE).is_some_and(|t| t == test) {
        return true;
    }
    let out = Command::new(std::env::current_exe().unwrap())
        .args([test, "--exact", "--test-threads=1", "--nocapture"])
        .env(ALONE, test)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    eprint!("{stderr}");
    assert!(
        out.status.success(),
        "{test} failed in its own process:\n{stdout}\n{stderr}"
    );
    assert!(
        stdout.contains("test result: ok. 1 passed"),
        "{test}: the child process did not run exactly this test:\n{stdout}"
    );
    false
}

/// Every `(config text, key)`: loading the text over the quick preset fails with an error
/// that names the file and the key.
pub fn assert_config_errors_name_the_key(cases: &[(&str, &str)]) {
    for (text, key) in cases {
        let err = TrainConfig::from_file_over(text, "my.toml", "quick")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("my.toml") && err.contains(key),
            "{text}: {err}"
        );
    }
}
