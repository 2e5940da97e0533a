//! SAC: learns InvertedPendulum-v5 on the CPU backend; the same seed gives the same run bit
//! for bit; M agents batched in one update equal the same agents trained alone; one update
//! agrees between the CPU backend and the WGSL kernels on the software adapter (lavapipe).

use contrairl_gpu::algo::episodes::record;
use contrairl_gpu::algo::sac::{GroundTruth, Sac, SacConfig, SacTrainer};
use contrairl_gpu::engine::testing::*;
use contrairl_gpu::engine::{Backend, CpuBackend, Transfers};
use contrairl_gpu::envs::{Env, EnvKind};
use contrairl_gpu::stats::mean_std;

/// CI-sized SAC: the paper's settings except smaller networks and batch.
fn small_config() -> SacConfig {
    SacConfig {
        hidden: vec![64, 64],
        batch_size: 64,
        ..SacConfig::default()
    }
}

fn pendulum_trainer(b: &CpuBackend, config: SacConfig, seeds: &[u64]) -> SacTrainer<CpuBackend> {
    let envs = seeds
        .iter()
        .map(|&s| Env::gymnasium(EnvKind::InvertedPendulum, s).unwrap())
        .collect();
    SacTrainer::new(b, config, envs, seeds, 1).unwrap()
}

#[test]
fn sac_solves_inverted_pendulum_on_cpu() {
    let b = CpuBackend::new();
    let mut t = pendulum_trainer(&b, small_config(), &[3]);
    let make = |s: u64| Env::gymnasium(EnvKind::InvertedPendulum, s);
    let eval = |t: &SacTrainer<CpuBackend>| {
        let policy = t.policy(&b, 0).unwrap();
        let eps = record(&make, &|o, a| policy.act(o, a), 10, 12_345).unwrap();
        eps.iter().map(|e| e.ret()).collect::<Vec<f64>>()
    };
    let (untrained, _) = mean_std(&eval(&t));
    assert!(
        untrained < 100.0,
        "the untrained policy already balances ({untrained})"
    );
    let steps = 12_000;
    t.train(&b, steps, &mut GroundTruth, &mut |_| {}).unwrap();
    let returns = eval(&t);
    let (mean, std) = mean_std(&returns);
    let train: Vec<f64> = t.env_loop.episodes[0]
        .iter()
        .map(|e| e.ground_truth_return)
        .collect();
    eprintln!(
        "InvertedPendulum: untrained {untrained:.1}, after {steps} steps {mean:.1} ± {std:.1}; last training returns {:?}",
        &train[train.len().saturating_sub(5)..]
    );
    assert!(mean >= 900.0, "mean return {mean} < 900 ({returns:?})");
}

/// Agent state as bits: actor params, both critics' params, log α, episodes (length, return).
type Fingerprint = (Vec<u32>, Vec<u32>, u32, Vec<(usize, u64)>);

/// Everything that defines agent `m`'s state after training.
fn fingerprint<B: Backend>(b: &B, t: &SacTrainer<B>, m: usize) -> Fingerprint {
    let s = &t.sac;
    let (o, a, k) = (s.obs_dim, s.act_dim, s.models);
    let actor1 = Sac::<B>::actor_spec(&s.config, 1, o, a);
    let critic1 = Sac::<B>::critic_spec(&s.config, 1, o, a);
    use contrairl_gpu::algo::sac::update::unstack_params;
    let actor = unstack_params(&actor1, k, &b.read(&s.actor.params).unwrap(), m);
    let critics = b.read(&s.critic.params).unwrap();
    let mut critic = unstack_params(&critic1, 2 * k, &critics, m);
    critic.extend(unstack_params(&critic1, 2 * k, &critics, k + m));
    let bits = |v: Vec<f32>| v.into_iter().map(f32::to_bits).collect::<Vec<_>>();
    let eps = t.env_loop.episodes[m]
        .iter()
        .map(|e| (e.length, e.ground_truth_return.to_bits()))
        .collect();
    (
        bits(actor),
        bits(critic),
        s.log_alpha(b).unwrap()[m].to_bits(),
        eps,
    )
}

fn short_config() -> SacConfig {
    SacConfig {
        hidden: vec![32, 32],
        batch_size: 32,
        learning_starts: 300,
        ..SacConfig::default()
    }
}

/// Same seed, same bits — with busy threads competing for the cores (GEMMs and reductions
/// split across the pool must not depend on scheduling).
#[test]
fn sac_same_seed_same_run_on_cpu() {
    let _hog = contrairl_gpu::engine::testing::CpuHog::start(2);
    let b = CpuBackend::new();
    let run = |seed| {
        let mut t = pendulum_trainer(&b, short_config(), &[seed]);
        t.train(&b, 450, &mut GroundTruth, &mut |_| {}).unwrap();
        assert_eq!(t.sac.updates, 150);
        fingerprint(&b, &t, 0)
    };
    let (x, y) = (run(5), run(5));
    assert!(!x.3.is_empty(), "no episode finished");
    assert_eq!(x, y, "same seed, different runs");
    assert_ne!(x.0, run(6).0, "the seed must matter");
}

#[test]
fn sac_batched_agents_equal_separate_runs() {
    let b = CpuBackend::new();
    let seeds = [11u64, 22];
    let mut both = pendulum_trainer(&b, short_config(), &seeds);
    both.train(&b, 600, &mut GroundTruth, &mut |_| {}).unwrap();
    for (m, &s) in seeds.iter().enumerate() {
        let mut alone = pendulum_trainer(&b, short_config(), &[s]);
        alone.train(&b, 600, &mut GroundTruth, &mut |_| {}).unwrap();
        assert_eq!(
            fingerprint(&b, &both, m),
            fingerprint(&b, &alone, 0),
            "agent {m} of M = 2 differs from its M = 1 run"
        );
    }
}

/// A few updates of M = 2 agents at small, tiling-breaking sizes; returns every parameter
/// and statistic after each update.
fn few_updates<B: Backend>(b: &B) -> Vec<(String, Vec<f32>)> {
    let (m, o, a) = (2, 5, 3);
    let config = SacConfig {
        hidden: vec![17, 9],
        batch_size: 33,
        ..SacConfig::default()
    };
    let bs = config.batch_size;
    let mut sac = Sac::new(b, config, o, a, &[1, 2]).unwrap();
    let mut out = Vec::new();
    for step in 0..3u64 {
        let obs = uniform(10 + step, m * bs * o, -2.0, 2.0);
        let act = uniform(20 + step, m * bs * a, -1.0, 1.0);
        let next = uniform(30 + step, m * bs * o, -2.0, 2.0);
        let r = uniform(40 + step, m * bs, -1.0, 1.0);
        let done: Vec<bool> = (0..m * bs).map(|i| i % 7 == 0).collect();
        sac.update(b, &obs, &act, &next, &r, &done).unwrap();
        let s = sac.stats(b).unwrap();
        out.push((format!("critic loss {step}"), s.critic_loss));
        out.push((format!("actor loss {step}"), s.actor_loss));
        out.push((format!("alpha loss {step}"), s.alpha_loss));
        out.push((format!("log alpha {step}"), sac.log_alpha(b).unwrap()));
        out.push((format!("actor {step}"), b.read(&sac.actor.params).unwrap()));
        out.push((
            format!("critic {step}"),
            b.read(&sac.critic.params).unwrap(),
        ));
        out.push((
            format!("target {step}"),
            b.read(&sac.critic_target.params).unwrap(),
        ));
    }
    out
}

/// An update chains GEMMs, RNG draws and three Adam steps; after Adam (whose first steps move
/// every parameter by ≈ lr regardless of the gradient's size) f32 differences stay ≈ 1e-5.
const TOL_SAC_UPDATE: Tol = Tol {
    rel: 1e-3,
    abs: 2e-5,
};

#[test]
fn sac_update_matches_between_cpu_and_software_adapter() {
    let Some(gpu) = software_or_skip() else {
        return;
    };
    let want = few_updates(&CpuBackend::new());
    let got = few_updates(&gpu);
    for ((name, g), (_, w)) in got.iter().zip(&want) {
        assert_close32(name, g, w, TOL_SAC_UPDATE);
    }
}

#[test]
fn sac_expert_command_trains_contexts_together_and_eval_loads_the_policy() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let bin = env!("CARGO_BIN_EXE_contrairl-gpu");
    let run = |args: &[&str]| {
        let o = std::process::Command::new(bin).args(args).output().unwrap();
        let s = |b: Vec<u8>| String::from_utf8(b).unwrap();
        (o.status.code(), s(o.stdout), s(o.stderr))
    };
    let contexts = "swimmer/joint-1/forward,swimmer/joint-2/forward";
    let (code, stdout, stderr) = run(&[
        "expert",
        "--env",
        "swimmer",
        "--algo",
        "sac",
        "--contexts",
        contexts,
        "--steps",
        "1100",
        "--sac-hidden",
        "16,16",
        "--sac-batch",
        "32",
        "--demo-episodes",
        "2",
        "--out",
        out,
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.contains("2 context(s) x 1100 env steps"), "{stdout}");
    assert_eq!(stdout.matches("expert return").count(), 2, "{stdout}");
    let table = std::fs::read_to_string(dir.path().join("returns.csv")).unwrap();
    assert_eq!(
        table.lines().filter(|l| l.contains(",sac,1100,")).count(),
        2,
        "{table}"
    );
    // <out>/<dynamics>/<goal>.npz beside <goal>.policy.safetensors
    let policy = dir
        .path()
        .join("joint-1")
        .join("forward.policy.safetensors");
    assert!(dir.path().join("joint-2").join("forward.npz").is_file());
    let (code, stdout, stderr) = run(&[
        "eval",
        "--policy",
        policy.to_str().unwrap(),
        "--context",
        "swimmer/joint-1/forward",
    ]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        // Swimmer never terminates: every episode runs to the time limit
        stdout.contains("return") && stdout.contains("over 10 episodes of 1000.0 ± 0.0 steps"),
        "{stdout}"
    );
    // rerunning skips the finished contexts
    let (code, stdout, _) = run(&[
        "expert",
        "--env",
        "swimmer",
        "--algo",
        "sac",
        "--contexts",
        contexts,
        "--steps",
        "1100",
        "--out",
        out,
    ]);
    assert_eq!(code, Some(0));
    assert_eq!(stdout.matches("done already").count(), 2, "{stdout}");
}

/// Episode ends in the replay: a termination (InvertedPendulum falls) stores `terminated`; a
/// time-limit end (Swimmer never terminates) stores `truncated` with the real last
/// observation as `next_obs`, not the observation after the automatic reset.
#[test]
fn sac_replay_keeps_truncation_apart_from_termination() {
    let b = CpuBackend::new();
    let config = SacConfig {
        hidden: vec![8],
        batch_size: 4,
        learning_starts: 10_000, // acting only
        ..SacConfig::default()
    };
    let mut t = pendulum_trainer(&b, config.clone(), &[1]);
    t.train(&b, 200, &mut GroundTruth, &mut |_| {}).unwrap();
    let rb = &t.env_loop.buffers[0];
    let ends: Vec<usize> = (0..rb.len() - 1).filter(|&i| rb.get(i).4).collect();
    assert!(!ends.is_empty(), "random actions should drop the pendulum");
    for &i in &ends {
        let (_, _, _, next, term, trunc) = rb.get(i);
        assert!(term && !trunc);
        assert_ne!(
            next,
            rb.get(i + 1).0,
            "s' of a termination must not be the reset obs"
        );
    }
    let env = Env::gymnasium(EnvKind::Swimmer, 2).unwrap();
    let mut t = SacTrainer::new(&b, config, vec![env], &[2], 1).unwrap();
    t.train(&b, 1001, &mut GroundTruth, &mut |_| {}).unwrap();
    let rb = &t.env_loop.buffers[0];
    assert!(
        (0..rb.len()).all(|i| !rb.get(i).4),
        "Swimmer never terminates"
    );
    let cut: Vec<usize> = (0..rb.len()).filter(|&i| rb.get(i).5).collect();
    assert_eq!(cut, vec![999]);
    let (_, _, _, next, _, _) = rb.get(999);
    let (reset_obs, ..) = rb.get(1000);
    assert_ne!(
        next, reset_obs,
        "a truncation bootstraps from the final obs, not the reset one"
    );
    assert_eq!(t.env_loop.episodes[0].len(), 1);
    assert!(t.env_loop.episodes[0][0].truncated && t.env_loop.episodes[0][0].length == 1000);
}

/// The GPU backend's transfer counters count what happens (an upload, a write, a readback
/// with the submit before it), the CPU backend reports none, one SAC update on the device is
/// its batch's five writes and one submit, with no readback, and a training
/// step of the trainer reads back only its actions.
#[test]
fn transfers_are_counted_and_a_sac_update_is_one_submit_without_readback() {
    let cpu = CpuBackend::new();
    assert_eq!(cpu.transfers(), Transfers::default());
    let Some(gpu) = software_or_skip() else {
        return;
    };
    let t0 = gpu.transfers();
    let mut buf = gpu.upload(&[1.0; 10]).unwrap();
    gpu.write(&mut buf, &[2.0; 10]).unwrap();
    assert_eq!(gpu.read(&buf).unwrap(), vec![2.0; 10]);
    let d = gpu.transfers() - t0;
    assert_eq!(
        (d.writes, d.readbacks, d.bytes_read, d.submits),
        (2, 1, 40, 1),
        "{d}"
    );
    assert!(d.bytes_written >= 80, "{d}");

    let (m, o, a) = (3, 17, 6);
    let config = SacConfig {
        hidden: vec![64, 64],
        batch_size: 64,
        ..SacConfig::default()
    };
    let bs = config.batch_size;
    let mut sac = Sac::new(&gpu, config, o, a, &[1, 2, 3]).unwrap();
    let obs = uniform(1, m * bs * o, -2.0, 2.0);
    let act = uniform(2, m * bs * a, -1.0, 1.0);
    let next = uniform(3, m * bs * o, -2.0, 2.0);
    let r = uniform(4, m * bs, -1.0, 1.0);
    let done = vec![false; m * bs];
    sac.update(&gpu, &obs, &act, &next, &r, &done).unwrap();
    let t1 = gpu.transfers();
    sac.update(&gpu, &obs, &act, &next, &r, &done).unwrap();
    let d = gpu.transfers() - t1;
    eprintln!("one SAC update, M = {m}, [64, 64], batch {bs}, on the software adapter: {d}");
    assert_eq!((d.submits, d.readbacks, d.writes), (1, 0, 5), "{d}");
    // the losses stay on the device until asked for
    let stats = sac.stats(&gpu).unwrap();
    assert!(stats.critic_loss.iter().all(|l| l.is_finite()));

    // a training step of the trainer: the actions are drawn on the device and are the one
    // readback, (M, A) floats; the update adds its five writes and no readback
    let envs = (0..2)
        .map(|s| Env::gymnasium(EnvKind::InvertedPendulum, s).unwrap())
        .collect();
    let config = SacConfig {
        learning_starts: 40,
        ..short_config()
    };
    let mut t = SacTrainer::new(&gpu, config, envs, &[4, 5], 1).unwrap();
    for _ in 0..45 {
        t.step(&gpu, &mut GroundTruth).unwrap();
    }
    let t2 = gpu.transfers();
    t.step(&gpu, &mut GroundTruth).unwrap();
    let d = gpu.transfers() - t2;
    eprintln!("one training step of the trainer, M = 2, on the software adapter: {d}");
    assert_eq!((d.readbacks, d.bytes_read), (1, 2 * 4), "{d}");
}

/// A SAC expert run extended from a checkpoint (`--steps 1000`, then `--steps 1500`) ends with
/// the policy of one straight `--steps 1500` run, byte for byte; a rerun with other contexts
/// is refused with a message naming the state file.
#[test]
fn sac_expert_resumes_from_its_checkpoint_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_contrairl-gpu");
    let run = |out: &std::path::Path, steps: &str, contexts: &str, more: &[&str]| {
        let o = std::process::Command::new(bin)
            .args(["expert", "--env", "swimmer", "--algo", "sac"])
            .args(["--contexts", contexts, "--steps", steps])
            .args(["--sac-hidden", "16,16", "--sac-batch", "32"])
            .args(["--checkpoint-every", "500", "--demo-episodes", "1"])
            .args(more)
            .arg("--out")
            .arg(out)
            .output()
            .unwrap();
        let s = |b: Vec<u8>| String::from_utf8(b).unwrap();
        (o.status.code(), s(o.stdout), s(o.stderr))
    };
    let contexts = "swimmer/joint-1/forward,swimmer/all-joints/backward";
    let (straight, extended) = (dir.path().join("straight"), dir.path().join("extended"));
    let (code, _, stderr) = run(&straight, "1500", contexts, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    let (code, _, stderr) = run(&extended, "1000", contexts, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    let (code, stdout, stderr) = run(&extended, "1500", contexts, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(
        stdout.contains("resuming the SAC run of 2 context(s) at 1000 env steps"),
        "{stdout}"
    );
    for f in [
        "joint-1/forward.policy.safetensors",
        "all-joints/backward.npz",
    ] {
        assert!(
            std::fs::read(straight.join(f)).unwrap() == std::fs::read(extended.join(f)).unwrap(),
            "{f} differs between the straight and the extended run"
        );
    }
    // an expert lost (as when a run is interrupted while writing them) is written again from
    // the state alone, the others left as they are
    std::fs::remove_file(extended.join("joint-1/forward.npz")).unwrap();
    let (code, stdout, stderr) = run(&extended, "1500", contexts, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(stdout.matches("expert return").count(), 1, "{stdout}");
    assert!(
        std::fs::read(straight.join("joint-1/forward.npz")).unwrap()
            == std::fs::read(extended.join("joint-1/forward.npz")).unwrap()
    );
    let (code, _, stderr) = run(&extended, "2000", contexts, &["--seed", "1"]);
    assert_eq!(code, Some(2));
    assert!(
        stderr.contains("sac.train.safetensors")
            && stderr.contains("holds a SAC run with seed 0, but this run has 1"),
        "{stderr}"
    );
    // another discount is another run: refused the same way, naming the config's γ
    let (code, _, stderr) = run(&extended, "2000", contexts, &["--sac-gamma", "0.9999"]);
    assert_eq!(code, Some(2));
    assert!(
        stderr.contains("holds a SAC run with config") && stderr.contains("gamma: 0.9999"),
        "{stderr}"
    );
    let (code, _, stderr) = run(&extended, "2000", contexts, &["--sac-gamma", "1"]);
    assert_eq!(code, Some(2));
    assert!(
        stderr.contains("--sac-gamma must be in (0, 1) (got 1)"),
        "{stderr}"
    );
    // a one-context run keeps its state beside the context's files
    let (code, _, stderr) = run(&extended, "600", "swimmer/joint-2/forward", &[]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(extended
        .join("joint-2/forward.sac.train.safetensors")
        .is_file());
}
