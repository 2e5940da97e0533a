//! ConTraIRL end to end on the shipped Swimmer demos: tiny runs on the CPU backend and on the
//! software adapter, backends agreeing on the losses and the reward, the objective's gradient
//! against finite differences, resume equal to an uninterrupted run, the learned reward's
//! ranking on held-out target-context states, and clean errors for bad inputs.

use std::path::Path;

use rand::{Rng, SeedableRng};
use std::process::Command;

use contrairl_gpu::algo::sac::SacPolicy;
use contrairl_gpu::data::checkpoint::Checkpoint;
use contrairl_gpu::data::demos::{digest, load_dir};
use contrairl_gpu::engine::testing::software_or_skip;
use contrairl_gpu::engine::testing::{assert_close32, Tol, TOL_FD};
use contrairl_gpu::engine::{Backend, CpuBackend};
use contrairl_gpu::envs::{ContextTable, EnvKind, Split};
use contrairl_gpu::irl::config::{RewardCombination, RewardSimilarity, TrainConfig};
use contrairl_gpu::irl::eval::metrics::read_rows;
use contrairl_gpu::irl::method::Method;
use contrairl_gpu::irl::methods::contrairl::{sample_batch, ContraModel, EncoderBatch};
use contrairl_gpu::irl::protocol::expert_pool::ExpertPool;
use contrairl_gpu::irl::protocol::seeds::{epoch_rng, EpochStream};
use contrairl_gpu::irl::run::{load_reward, resume, train_new, Quiet, RunSpec};

use crate::common::{
    assert_one_short_epoch, assert_run_files, cli, config, demos, pool, spec, BIN,
};

/// The losses of one encoder update on two backends (f32, different summation orders).
const TOL_LOSS: Tol = Tol {
    rel: 1e-4,
    abs: 1e-5,
};
/// Gradients and rewards across backends.
const TOL_GRAD: Tol = Tol {
    rel: 2e-3,
    abs: 1e-5,
};

const TINY: &str = r#"
[run]
epochs = 2
eval_episodes = 1
[encoder]
batch = 96
updates_per_epoch = 4
[policy]
updates_per_epoch = 150
learning_starts = 100
batch_size = 32
hidden = [16, 16]
"#;

fn tiny() -> TrainConfig {
    config(TINY)
}

/// An encoder batch whose "learner" rows are expert states with noise, labelled by context.
fn batch(config: &TrainConfig, table: &ContextTable, pool: &ExpertPool) -> EncoderBatch {
    let ids: Vec<(u32, u32)> = table
        .contexts
        .iter()
        .map(|c| (c.dynamics as u32, c.goal as u32))
        .collect();
    let mut rng = epoch_rng(EpochStream::Contrairl, 3, 1);
    let raw: Vec<f32> = (0..pool.len() * pool.obs_dim)
        .map(|i| (i % 7) as f32 * 0.1 - 0.3)
        .collect();
    let mut learner =
        |_m: usize, rng: &mut rand_chacha::ChaCha8Rng, obs: &mut Vec<f32>, phase: &mut Vec<f32>| {
            let i = rand::Rng::gen_range(rng, 0..pool.len());
            obs.extend_from_slice(&raw[i * pool.obs_dim..(i + 1) * pool.obs_dim]);
            phase.push(pool.phase[i]);
        };
    sample_batch(
        pool,
        config.encoder.batch,
        config.encoder.sampling,
        &mut rng,
        &ids,
        &mut learner,
    )
}

fn model<B: Backend>(b: &B, config: &TrainConfig, table: &ContextTable) -> ContraModel<B> {
    ContraModel::new(
        b,
        &config.encoder,
        EnvKind::Swimmer.obs_dim(),
        table.dynamics.len(),
        table.goals.len(),
        &contrairl_gpu::irl::protocol::contexts::context_ids(table),
        256,
        11,
    )
    .unwrap()
}

#[test]
fn tiny_run_on_cpu_writes_the_run_directory() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let md = train_new(
        &CpuBackend::new(),
        &run,
        &spec(Method::Contrairl),
        &tiny(),
        &mut Quiet,
    )
    .unwrap();
    assert!(
        md.contains("Target contexts") && md.contains("swimmer/all-joints/forward"),
        "{md}"
    );
    assert_run_files(&run);
    let rows = read_rows(&run.join("metrics.jsonl")).unwrap();
    assert_eq!(rows.len(), 2 * 6);
    assert!(rows
        .iter()
        .all(|r| r.ground_truth_return.is_finite() && r.loss_total.is_finite()));
    assert_eq!(rows.last().unwrap().env_steps, 100 + 2 * 150);
    let csv = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 12);
    // the profile: every epoch's phases, and they add up to the epoch's wall time
    let timings = std::fs::read_to_string(run.join("timings.csv")).unwrap();
    assert_eq!(
        timings.lines().next(),
        Some("epoch,phase,seconds,cpu_seconds,threads")
    );
    for epoch in ["1", "2"] {
        let phases: Vec<(&str, f64)> = timings
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|f| f[0] == epoch)
            .map(|f| (f[1], f[2].parse::<f64>().unwrap()))
            .collect();
        let names: Vec<&str> = phases.iter().map(|p| p.0).collect();
        for want in [
            "act",
            "env step",
            "sac update",
            "relabel",
            "reward learning",
            "evaluate",
            "checkpoint",
            "other",
            "epoch",
        ] {
            assert!(
                names.contains(&want),
                "epoch {epoch}: no `{want}` in {names:?}"
            );
        }
        let (parts, total): (f64, f64) = (
            phases.iter().filter(|p| p.0 != "epoch").map(|p| p.1).sum(),
            phases.iter().find(|p| p.0 == "epoch").unwrap().1,
        );
        assert!(
            (parts - total).abs() < 1e-3 * total.max(1.0),
            "{parts} vs {total}"
        );
        // the CPU seconds beside them, within what the run's threads could spend (the compute
        // pool and the envs' pool each have `threads`; idle rayon workers spin briefly)
        let epoch_row: Vec<&str> = timings
            .lines()
            .map(|l| l.split(',').collect::<Vec<_>>())
            .find(|f| f[0] == epoch && f[1] == "epoch")
            .unwrap();
        let (cpu, threads): (f64, f64) =
            (epoch_row[3].parse().unwrap(), epoch_row[4].parse().unwrap());
        assert!(
            cpu > 0.0 && cpu <= 2.0 * total * threads + 0.05,
            "{epoch_row:?}"
        );
    }
    // the written config reloads to the same config
    let back = TrainConfig::parse(
        &std::fs::read_to_string(run.join("config.toml")).unwrap(),
        "config.toml",
    )
    .unwrap();
    assert_eq!(back, tiny());
    // run.toml records the digest of the demo files the run read
    let recorded: RunSpec =
        toml::from_str(&std::fs::read_to_string(run.join("run.toml")).unwrap()).unwrap();
    let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
    assert_eq!(
        recorded.demos_sha256.as_deref(),
        Some(digest(&demos(), &table).unwrap().as_str())
    );
    // the agents' policies are loadable by `eval`
    let out = Command::new(BIN)
        .args([
            "eval",
            "--episodes",
            "1",
            "--context",
            "swimmer/joint-1/forward",
            "--policy",
        ])
        .arg(run.join("checkpoints/policies/joint-1/forward.policy.safetensors"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // and the reward probe of the run
    let out = Command::new(BIN)
        .args(["reward-check", "--episodes", "1", "--run"])
        .arg(&run)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("swimmer/joint-2/backward") && text.contains("Pearson r"),
        "{text}"
    );
    assert!(std::fs::read_to_string(run.join("summary.md"))
        .unwrap()
        .contains("Reward probe"));
}

/// The same run on the software adapter, one short epoch.
#[test]
fn tiny_run_on_the_software_adapter() {
    let Some(b) = software_or_skip() else { return };
    assert_one_short_epoch(&b, Method::Contrairl, &tiny(), "Target contexts");
}

#[test]
fn losses_gradients_and_reward_match_between_backends() {
    let Some(gpu) = software_or_skip() else {
        return;
    };
    let cpu = CpuBackend::new();
    let mut config = tiny();
    config.encoder.joint_weight = 0.5; // the joint space's losses and share of the reward too
    let (table, pool) = pool(&config);
    let batch = batch(&config, &table, &pool);
    let mut mc = model(&cpu, &config, &table);
    let mut mg = model(&gpu, &config, &table);
    mc.refresh_centroids(&cpu, &pool).unwrap();
    mg.refresh_centroids(&gpu, &pool).unwrap();
    assert_close32(
        "centroids d",
        &mg.dynamics.centroids.data,
        &mc.dynamics.centroids.data,
        TOL_GRAD,
    );
    let lc = mc.loss_and_grads(&cpu, &batch).unwrap();
    let lg = mg.loss_and_grads(&gpu, &batch).unwrap();
    let v = |l: &contrairl_gpu::irl::methods::contrairl::EncoderLosses| l.parts().to_vec();
    assert_close32("losses", &v(&lg), &v(&lc), TOL_LOSS);
    for (what, gc, gg) in [
        (
            "dyn trunk grads",
            &mc.dynamics.encoder.trunk.grads,
            &mg.dynamics.encoder.trunk.grads,
        ),
        (
            "goal hyper grads",
            &mc.goal.encoder.input.ctx.grads,
            &mg.goal.encoder.input.ctx.grads,
        ),
        (
            "joint trunk grads",
            &mc.joint.as_ref().unwrap().space.encoder.trunk.grads,
            &mg.joint.as_ref().unwrap().space.encoder.trunk.grads,
        ),
    ] {
        assert_close32(what, &gpu.read(gg).unwrap(), gc, TOL_GRAD);
    }
    let n = 700; // not a multiple of the inference chunk or a workgroup
    let states = &pool.states[..n * pool.obs_dim];
    let rc = mc
        .reward(
            &cpu,
            states,
            &pool.dynamics[..n],
            &pool.goal[..n],
            &pool.phase[..n],
        )
        .unwrap();
    let rg = mg
        .reward(
            &gpu,
            states,
            &pool.dynamics[..n],
            &pool.goal[..n],
            &pool.phase[..n],
        )
        .unwrap();
    assert_close32("reward", &rg, &rc, TOL_GRAD);
}

/// Parameters of `space` (0 dynamics, 1 goal, 2 joint), `part` (0 trunk, 1 hypernetwork).
fn param(m: &mut ContraModel<CpuBackend>, space: usize, part: usize) -> &mut Vec<f32> {
    let s = match space {
        0 => &mut m.dynamics,
        1 => &mut m.goal,
        _ => &mut m.joint.as_mut().unwrap().space,
    };
    if part == 0 {
        &mut s.encoder.trunk.params
    } else {
        &mut s.encoder.input.ctx.params
    }
}

/// dL_total/dθ against central differences for parameters of all three encoders (the joint
/// space of `encoder.joint_weight` included). The margins are set so every hinge is active
/// (ε = −1), which makes the loss smooth apart from ReLU kinks.
#[test]
fn objective_gradient_matches_finite_differences() {
    let cpu = CpuBackend::new();
    let mut config = tiny();
    config.encoder.batch = 24;
    config.encoder.joint_weight = 1.0;
    for s in [&mut config.encoder.dynamics, &mut config.encoder.goal] {
        s.diff_margin = -1.0;
        s.margin_range = [-1.0, -1.0];
        s.expert_learner_margin = -1.0;
    }
    let (table, pool) = pool(&config);
    let batch = batch(&config, &table, &pool);
    let mut m = model(&cpu, &config, &table);
    m.refresh_centroids(&cpu, &pool).unwrap();
    m.loss_and_grads(&cpu, &batch).unwrap();
    let h = 1e-2f32;
    let mut checked = 0;
    for space in 0..3 {
        for part in 0..2 {
            let grads = {
                let s = match space {
                    0 => &m.dynamics,
                    1 => &m.goal,
                    _ => &m.joint.as_ref().unwrap().space,
                };
                if part == 0 {
                    s.encoder.trunk.grads.clone()
                } else {
                    s.encoder.input.ctx.grads.clone()
                }
            };
            let len = grads.len();
            for j in (0..len).step_by((len / 6).max(1)) {
                let eval = |delta: f32, m: &mut ContraModel<CpuBackend>| {
                    param(m, space, part)[j] += delta;
                    let l = m.loss_and_grads(&cpu, &batch).unwrap().total();
                    param(m, space, part)[j] -= delta;
                    l as f64
                };
                let fd = (eval(h, &mut m) - eval(-h, &mut m)) / (2.0 * h as f64);
                assert_close32(
                    &format!("space {space} part {part} param {j}"),
                    &[grads[j]],
                    &[fd as f32],
                    TOL_FD,
                );
                checked += 1;
            }
        }
    }
    assert!(checked >= 30, "{checked}");
}

fn tensors_equal(a: &Path, b: &Path) {
    let (x, y) = (Checkpoint::load(a).unwrap(), Checkpoint::load(b).unwrap());
    assert_eq!(
        x.tensors.keys().collect::<Vec<_>>(),
        y.tensors.keys().collect::<Vec<_>>()
    );
    for (k, t) in &x.tensors {
        assert!(t == &y.tensors[k], "tensor {k} differs after resume");
    }
}

#[test]
fn resume_reaches_the_uninterrupted_result() {
    let cpu = CpuBackend::new();
    let dir = tempfile::tempdir().unwrap();
    let (full, split) = (dir.path().join("full"), dir.path().join("split"));
    train_new(&cpu, &full, &spec(Method::Contrairl), &tiny(), &mut Quiet).unwrap();
    let mut first = tiny();
    first.run.epochs = 1;
    train_new(&cpu, &split, &spec(Method::Contrairl), &first, &mut Quiet).unwrap();
    resume(&cpu, &split, Some(2), &mut Quiet).unwrap();
    tensors_equal(
        &full.join("checkpoints/state.safetensors"),
        &split.join("checkpoints/state.safetensors"),
    );
    let strip = |p: &Path| {
        read_rows(&p.join("metrics.jsonl"))
            .unwrap()
            .into_iter()
            .map(|mut r| {
                r.wall_s = 0.0;
                r
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(strip(&full), strip(&split));
}

/// After a short run, on held-out trajectories of the target contexts (never given to
/// training: only a 20% prefix of trajectory 0 is), the learned reward ranks expert states
/// above the states of a uniform-random policy and above the learner's states, on average over
/// the target contexts (per-context figures of longer runs: README, `reward-check`).
#[test]
fn learned_reward_ranks_expert_states_first_on_targets() {
    let cpu = CpuBackend::new();
    let mut config = tiny();
    config.run.epochs = 6;
    config.encoder.batch = 512;
    config.encoder.updates_per_epoch = 50;
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    train_new(&cpu, &run, &spec(Method::Contrairl), &config, &mut Quiet).unwrap();
    let mut reward = load_reward(&cpu, &run).unwrap();
    let table = reward.table.clone();
    let sets = load_dir(&demos(), &table).unwrap();
    let env_model = contrairl_gpu::envs::Env::load_model(EnvKind::Swimmer).unwrap();
    let o = EnvKind::Swimmer.obs_dim();
    let mut mean_reward = |ctx: &str, obs: &[f32]| {
        let n = obs.len() / o - 1;
        let phase: Vec<f32> = (1..=n).map(|t| t as f32 / 1000.0).collect();
        let r = reward.reward(&cpu, ctx, &obs[o..], &phase).unwrap();
        r.iter().map(|&x| x as f64).sum::<f64>() / n as f64
    };
    let (mut expert, mut random, mut learner) = (0.0, 0.0, 0.0);
    let mut report = String::new();
    for c in table.of_split(Split::Target) {
        let e = sets[c.id].trajectories[1..4]
            .iter()
            .map(|t| mean_reward(&c.name, &t.obs))
            .sum::<f64>()
            / 3.0;
        let make_env =
            |s: u64| contrairl_gpu::envs::Env::for_context(&table, c, env_model.clone(), s);
        let rng = std::sync::Mutex::new(rand_chacha::ChaCha8Rng::seed_from_u64(c.id as u64));
        let uniform = |_: &[f64], a: &mut [f32]| {
            let mut rng = rng.lock().unwrap();
            a.iter_mut().for_each(|v| *v = rng.gen_range(-1.0..1.0));
        };
        let rnd = contrairl_gpu::algo::episodes::record(&make_env, &uniform, 1, 5).unwrap();
        let r = mean_reward(&c.name, &rnd[0].obs);
        let path = run.join(format!(
            "checkpoints/policies/{}/{}.policy.safetensors",
            table.dynamics_of(c).name,
            table.goal_of(c).name
        ));
        let ck = Checkpoint::load(&path).unwrap();
        let policy = SacPolicy::from_checkpoint(&ck, EnvKind::Swimmer).unwrap();
        let act = |x: &[f64], a: &mut [f32]| policy.act(x, a);
        let lt = contrairl_gpu::algo::episodes::record(&make_env, &act, 1, 5).unwrap();
        let l = mean_reward(&c.name, &lt[0].obs);
        report.push_str(&format!(
            "{}: expert {e:.3} random {r:.3} learner {l:.3}\n",
            c.name
        ));
        expert += e;
        random += r;
        learner += l;
    }
    assert!(expert > random && expert > learner, "{report}");
}

#[test]
fn resume_refuses_demo_files_that_changed() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    std::fs::create_dir_all(&run).unwrap();
    let stale = RunSpec {
        demos_sha256: Some("0".repeat(64)),
        ..spec(Method::Contrairl)
    };
    std::fs::write(run.join("run.toml"), toml::to_string(&stale).unwrap()).unwrap();
    std::fs::write(run.join("config.toml"), tiny().to_toml()).unwrap();
    let full = format!(
        "{:#}",
        resume(&CpuBackend::new(), &run, None, &mut Quiet).unwrap_err()
    );
    assert!(
        full.contains("cannot resume")
            && full.contains("changed since the run started")
            && full.contains(&"0".repeat(64)),
        "{full}"
    );
    assert!(!run.join("metrics.jsonl").exists(), "nothing was trained");
}

#[test]
fn bad_demo_dirs_and_runs_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("run").display().to_string();
    // `train ARGS --out <tmp> --device cpu` must fail with exit 2; its stderr
    let train_err = |args: &[&str]| {
        let mut all = vec!["train"];
        all.extend_from_slice(args);
        all.extend_from_slice(&["--out", &out, "--device", "cpu"]);
        let (code, _, err) = cli(&all, &[]);
        assert_eq!(code, 2, "{args:?}: {err}");
        err
    };
    let missing = d.join("nope").display().to_string();
    let err = train_err(&["--demos", &missing]);
    assert!(err.contains("not a directory"), "{err}");
    // a demo directory lacking one context
    let partial = d.join("partial");
    for entry in ["joint-1", "joint-2", "all-joints"] {
        std::fs::create_dir_all(partial.join(entry)).unwrap();
        for goal in ["forward", "backward"] {
            if entry == "joint-2" && goal == "backward" {
                continue;
            }
            std::fs::copy(
                demos().join(entry).join(format!("{goal}.npz")),
                partial.join(entry).join(format!("{goal}.npz")),
            )
            .unwrap();
        }
    }
    let partial_s = partial.display().to_string();
    let err = train_err(&["--demos", &partial_s]);
    assert!(
        err.contains("joint-2/backward") && err.contains("missing"),
        "{err}"
    );
    // demos of another env
    let cheetah = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/demos/halfcheetah");
    let err = train_err(&["--env", "swimmer", "--demos", cheetah.to_str().unwrap()]);
    assert!(
        err.contains("missing") || err.contains("HalfCheetah"),
        "{err}"
    );
    // a corrupt demo file
    std::fs::write(partial.join("joint-2/backward.npz"), b"not a zip").unwrap();
    let err = train_err(&["--demos", &partial_s]);
    assert!(err.contains("backward.npz"), "{err}");
    // unknown preset, config typo
    let err = train_err(&["--preset", "fast"]);
    assert!(
        err.contains("unknown preset `fast`") && err.contains("quick"),
        "{err}"
    );
    let cfg = d.join("c.toml");
    std::fs::write(&cfg, "[encoder]\nbatchsize = 3\n").unwrap();
    let err = train_err(&["--config", cfg.to_str().unwrap()]);
    assert!(err.contains("batchsize"), "{err}");
    // an --out that already holds a run is not overwritten
    let taken = d.join("taken");
    std::fs::create_dir_all(&taken).unwrap();
    std::fs::write(taken.join("run.toml"), "env = \"swimmer\"\n").unwrap();
    let (code, _, err) = cli(
        &["train", "--out", taken.to_str().unwrap(), "--device", "cpu"],
        &[],
    );
    assert_eq!(code, 2);
    assert!(
        err.contains("already holds a run") && err.contains("--resume"),
        "{err}"
    );
    // resume of a directory that holds no run
    let (code, _, err) = cli(&["train", "--resume", &missing, "--device", "cpu"], &[]);
    assert_eq!(code, 2);
    assert!(err.contains("not a run directory"), "{err}");
}

/// The ablations of the paper's Sec. 5.2 as config switches: without temporal alignment each
/// factor has one centroid and the reward ignores the phase; without factorisation one space
/// is conditioned on the joint context, so a target pairing's buffer holds only its own 20%
/// prefix (nothing past ψ = 0.2 + δ), and its losses are the only ones.
#[test]
fn ablations_change_what_the_model_conditions_on() {
    let cpu = CpuBackend::new();
    let mut config = tiny();
    config.encoder.joint_weight = 0.0; // the paper's ablations have no joint space
    config.encoder.temporal_alignment = false;
    let (table, pool) = pool(&config);
    let mut m = model(&cpu, &config, &table);
    m.refresh_centroids(&cpu, &pool).unwrap();
    let n = 50;
    let s = &pool.states[..n * pool.obs_dim];
    let (d, g) = (&pool.dynamics[..n], &pool.goal[..n]);
    let early = m.reward(&cpu, s, d, g, &vec![0.0; n]).unwrap();
    let late = m.reward(&cpu, s, d, g, &vec![0.9; n]).unwrap();
    assert_eq!(
        early, late,
        "without temporal alignment the reward ignores the phase"
    );
    m.loss_and_grads(&cpu, &batch(&config, &table, &pool))
        .unwrap();

    let mut config = tiny();
    config.encoder.joint_weight = 0.0;
    config.encoder.factorized = false;
    let mut m = model(&cpu, &config, &table);
    assert_eq!(m.dynamics.groups, table.contexts.len());
    m.refresh_centroids(&cpu, &pool).unwrap();
    let c = &m.dynamics.centroids;
    for ctx in table.of_split(Split::Target) {
        let filled = |psi: f32| c.counts[ctx.id * c.bins + c.bin(psi)];
        assert!(filled(0.1) > 0, "{}", ctx.name);
        assert_eq!(filled(0.5), 0, "{}: a target has only its prefix", ctx.name);
    }
    let factorized = model(&cpu, &tiny(), &table);
    assert_eq!(factorized.dynamics.groups, table.dynamics.len());
    let l = m
        .loss_and_grads(&cpu, &batch(&config, &table, &pool))
        .unwrap();
    assert!(l.structure_d > 0.0 && l.structure_g == 0.0 && l.expert_learner_g == 0.0);
}

#[test]
fn reward_combination_joins_the_two_similarities() {
    let cpu = CpuBackend::new();
    let mut config = tiny();
    config.encoder.joint_weight = 0.0; // Eq. 3's spaces alone
    let (table, pool) = pool(&config);
    let mut m = model(&cpu, &config, &table);
    m.refresh_centroids(&cpu, &pool).unwrap();
    let n = 300;
    // expert states moved off the demos, where the two spaces' similarities part
    let moved: Vec<f32> = pool.states[..n * pool.obs_dim]
        .iter()
        .enumerate()
        .map(|(i, x)| -1.5 * x + (i % 5) as f32 * 0.4)
        .collect();
    let s = &moved[..];
    let (d, g, p) = (&pool.dynamics[..n], &pool.goal[..n], &pool.phase[..n]);
    let sd = m.dynamics.similarity(&cpu, s, d, p).unwrap();
    let sg = m.goal.similarity(&cpu, s, g, p).unwrap();
    let mean = m.reward(&cpu, s, d, g, p).unwrap();
    m.config.reward_combination = RewardCombination::Min;
    let min = m.reward(&cpu, s, d, g, p).unwrap();
    m.config.reward_combination = RewardCombination::Weighted;
    m.config.reward_min_weight = 0.75;
    let weighted = m.reward(&cpu, s, d, g, p).unwrap();
    m.config.reward_combination = RewardCombination::Mean;
    m.config.reward_similarity = RewardSimilarity::Angle;
    let angle = m.reward(&cpu, s, d, g, p).unwrap();
    m.config.reward_similarity = RewardSimilarity::AngleFloor;
    let angle_floor = m.reward(&cpu, s, d, g, p).unwrap();
    let mut differ = 0;
    for i in 0..n {
        assert_eq!(mean[i], 0.5 * (sd[i] + sg[i]), "Eq. 3 at row {i}");
        assert_eq!(min[i], sd[i].min(sg[i]), "min at row {i}");
        let (lo, hi) = (sd[i].min(sg[i]), sd[i].max(sg[i]));
        assert_eq!(weighted[i], 0.75 * lo + 0.25 * hi, "weighted at row {i}");
        let a = |c: f32| 1.0 - 2.0 / std::f32::consts::PI * c.clamp(-1.0, 1.0).acos();
        assert!(
            (angle[i] - 0.5 * (a(sd[i]) + a(sg[i]))).abs() < 1e-6,
            "angle at row {i}"
        );
        let f = |c: f32| if c >= 0.0 { c } else { c.max(-1.0).asin() };
        assert!(
            (angle_floor[i] - 0.5 * (f(sd[i]) + f(sg[i]))).abs() < 1e-6,
            "angle-floor at row {i}"
        );
        differ += usize::from((sd[i] - sg[i]).abs() > 1e-3);
    }
    assert!(
        differ > n / 2,
        "the spaces agree on {} of {n} rows",
        n - differ
    );
}

/// The joint space (`encoder.joint_weight`) is the "w/o F" ablation's space trained beside the
/// factorised two: its losses are that ablation's on the same batch, the factorised losses are
/// unchanged, and the reward is the ablation's where the context's own demos reach the phase
/// bin (all of a source, a target's prefix) and Eq. 3 elsewhere, blended by the weight.
#[test]
fn joint_space_takes_the_reward_where_the_context_has_demos() {
    let cpu = CpuBackend::new();
    let mut plain = tiny();
    plain.encoder.joint_weight = 0.0; // the paper's two spaces (the quick preset has 1.0)
    let (table, pool) = pool(&plain);
    let mut joint = plain.clone();
    joint.encoder.joint_weight = 1.0;
    let mut ablation = plain.clone();
    ablation.encoder.factorized = false;
    let mut both = joint.clone();
    both.encoder.factorized = false;
    let err = ContraModel::new(&cpu, &both.encoder, 8, 3, 2, &[(0, 0)], 16, 0)
        .err()
        .expect("a joint space without factorisation is refused")
        .to_string();
    assert!(
        err.contains("joint_weight") && err.contains("factorized"),
        "{err}"
    );
    let batch = batch(&plain, &table, &pool);
    let mut m0 = model(&cpu, &plain, &table);
    let mut mj = model(&cpu, &joint, &table);
    let mut mf = model(&cpu, &ablation, &table);
    for m in [&mut m0, &mut mj, &mut mf] {
        m.refresh_centroids(&cpu, &pool).unwrap();
    }
    let (l0, lj, lf) = (
        m0.loss_and_grads(&cpu, &batch).unwrap(),
        mj.loss_and_grads(&cpu, &batch).unwrap(),
        mf.loss_and_grads(&cpu, &batch).unwrap(),
    );
    assert_eq!(lj.parts()[..6], l0.parts()[..6], "the factorised losses");
    assert_eq!(
        l0.parts()[6..],
        [0.0; 4],
        "no joint losses without the switch"
    );
    assert_eq!(
        [
            lj.structure_joint,
            lj.expert_learner_joint,
            lj.calib_joint_expert,
            lj.calib_joint_learner
        ],
        [
            lf.structure_d,
            lf.expert_learner_d,
            lf.calib_expert,
            lf.calib_learner
        ],
        "the joint space's losses are the ablation's"
    );
    assert!(lj.structure_joint > 0.0);
    let names: Vec<&str> = mj
        .abstractions(
            &cpu,
            &pool.states[..pool.obs_dim],
            &pool.dynamics[..1],
            &pool.goal[..1],
        )
        .unwrap()
        .iter()
        .map(|a| a.name)
        .collect();
    assert_eq!(names, ["Φ_d", "Φ_g", "Φ_dg"]);

    // every context's rows at ψ = 0.1 (all have demos there) and ψ = 0.5 (only the sources)
    let (mut s, mut d, mut g, mut p, mut target) = (vec![], vec![], vec![], vec![], vec![]);
    for ctx in &table.contexts {
        let i = (0..pool.len())
            .find(|&i| pool.dynamics[i] == ctx.dynamics as u32 && pool.goal[i] == ctx.goal as u32)
            .unwrap();
        for psi in [0.1, 0.5] {
            s.extend_from_slice(&pool.states[i * pool.obs_dim..(i + 1) * pool.obs_dim]);
            d.push(ctx.dynamics as u32);
            g.push(ctx.goal as u32);
            p.push(psi);
            target.push(ctx.split == Split::Target && psi == 0.5);
        }
    }
    assert!(target.iter().any(|&t| t) && target.iter().any(|&t| !t));
    let r0 = m0.reward(&cpu, &s, &d, &g, &p).unwrap();
    let rf = mf.reward(&cpu, &s, &d, &g, &p).unwrap();
    let rj = mj.reward(&cpu, &s, &d, &g, &p).unwrap();
    mj.config.joint_weight = 0.25;
    let blend = mj.reward(&cpu, &s, &d, &g, &p).unwrap();
    for i in 0..r0.len() {
        if target[i] {
            assert_eq!(rj[i], r0[i], "row {i}: no own demos at the phase, Eq. 3");
            assert_eq!(blend[i], r0[i], "row {i}");
        } else {
            assert_eq!(
                rj[i], rf[i],
                "row {i}: own demos at the phase, the joint space"
            );
            assert_eq!(blend[i], 0.75 * r0[i] + 0.25 * rf[i], "row {i}");
        }
    }
    assert!(
        (0..r0.len()).any(|i| !target[i] && (rf[i] - r0[i]).abs() > 1e-3),
        "the joint and factorised rewards never part: {r0:?} {rf:?}"
    );
}
