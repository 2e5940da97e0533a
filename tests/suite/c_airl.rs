//! C-AIRL (the paper's context-conditioned AIRL-ME baseline) on the shipped Swimmer demos: a
//! tiny CPU run that writes the run directory, resumes bit for bit and whose reward-check
//! works, and a tiny run on the software adapter; its loss gradient against central finite differences; CPU and software adapter
//! agreeing; the expert transitions of the protocol; and a mismatched method refused with
//! one clear error line; config errors naming the key.

use rand::{Rng, SeedableRng};

use contrairl_gpu::engine::testing::{assert_close32, software_or_skip, Tol, TOL_FD};
use contrairl_gpu::engine::{Backend, CpuBackend};
use contrairl_gpu::envs::Split;
use contrairl_gpu::irl::config::{TargetSubset, TrainConfig};
use contrairl_gpu::irl::eval::metrics::read_rows;
use contrairl_gpu::irl::method::Method;
use contrairl_gpu::irl::methods::c_airl::{CAirlConfig, DiscBatch, DiscLosses, Discriminator};
use contrairl_gpu::irl::run::{train_new, Quiet};

use crate::common::{
    assert_config_errors_name_the_key, assert_not_resumed_as, assert_one_short_epoch,
    assert_other_methods_refused, assert_resume_matches, assert_run_files, cli, config, pool, spec,
};

/// Losses of one update on two backends (f32, different summation orders).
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
[policy]
updates_per_epoch = 150
learning_starts = 100
batch_size = 32
hidden = [16, 16]
[c_airl]
batch = 48
updates_per_epoch = 3
reward_hidden = [16, 16]
shaping_hidden = [16, 16]
lambda_gp = 10.0
"#;

fn tiny() -> TrainConfig {
    config(TINY)
}

#[test]
fn tiny_c_airl_run_writes_resumes_and_inspects() {
    let cpu = CpuBackend::new();
    let dir = tempfile::tempdir().unwrap();
    let (full, split) = (dir.path().join("full"), dir.path().join("split"));
    let md = train_new(&cpu, &full, &spec(Method::CAirl), &tiny(), &mut Quiet).unwrap();
    assert!(
        md.contains("# C-AIRL on swimmer") && md.contains("Target contexts"),
        "{md}"
    );
    assert_run_files(&full);
    let rows = read_rows(&full.join("metrics.jsonl")).unwrap();
    assert_eq!(rows.len(), 2 * 6);
    for r in &rows {
        assert!(r.loss_total.is_finite() && r.loss_total > 0.0, "{r:?}");
        let (e, l) = (r.losses["loss_disc_expert"], r.losses["loss_disc_learner"]);
        let p = r.losses["loss_disc_penalty"];
        assert!(p > 0.0, "{r:?}");
        assert!((r.loss_total - 0.5 * (e + l) - p).abs() < 1e-5, "{r:?}");
        assert!(r.learned_return.is_finite());
    }
    let csv = std::fs::read_to_string(full.join("metrics.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.contains(",loss_total,loss_disc_expert,loss_disc_learner,disc_accuracy_expert,disc_accuracy_learner,loss_disc_penalty,pearson_r_epoch"),
        "{header}"
    );
    assert_eq!(csv.lines().count(), 1 + 12);
    // the config written is the one trained, [c_airl] included
    let back = TrainConfig::parse(
        &std::fs::read_to_string(full.join("config.toml")).unwrap(),
        "config.toml",
    )
    .unwrap();
    assert_eq!(back, tiny());

    // resume equals no interruption, bit for bit
    assert_resume_matches(&cpu, &full, &split, &spec(Method::CAirl), &tiny());

    // reward-check reads the C-AIRL reward
    let (code, out, err) = cli(&["reward-check", "--episodes", "1", "--run"], &[&full]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("(C-AIRL)")
            && out.contains("swimmer/joint-2/backward")
            && out.contains("Pearson r")
            && out.contains("Cross-context preference"),
        "{out}"
    );
    assert!(full.join("inspect/preference.csv").is_file());

    // every other method is refused, by reward-check and by --resume
    assert_other_methods_refused(&full, dir.path(), Method::CAirl);
}

/// The same run on the software adapter (WGSL kernels end to end), one short epoch.
#[test]
fn tiny_c_airl_run_on_the_software_adapter() {
    let Some(b) = software_or_skip() else { return };
    assert_one_short_epoch(&b, Method::CAirl, &tiny(), "# C-AIRL on swimmer");
}

/// A ConTraIRL run directory (its first epoch not finished: run.toml and config.toml) is not
/// resumed as C-AIRL.
#[test]
fn a_contrairl_run_is_not_resumed_as_c_airl() {
    assert_not_resumed_as(Method::Contrairl, Method::CAirl, &tiny());
}

/// The expert transitions are consecutive states of one trajectory: 200 in a target's
/// 201-state prefix, none across trajectories; a strided target subset has none, which
/// C-AIRL refuses by name.
#[test]
fn expert_transitions_follow_the_protocol() {
    let config = tiny();
    let (table, pool) = pool(&config);
    for c in &table.contexts {
        let rows = &pool.rows_of_context[c.id];
        let pairs = rows.iter().filter(|&&i| pool.next[i].is_some()).count();
        if c.split == Split::Target {
            assert_eq!(rows.len(), 201, "{}", c.name);
            assert_eq!(pairs, 200, "{}", c.name);
        } else {
            let trajectories = rows.iter().filter(|&&i| pool.phase[i] == 0.0).count();
            assert_eq!(pairs, rows.len() - trajectories, "{}", c.name);
        }
        for &i in rows {
            if let Some(j) = pool.next[i] {
                assert_eq!(j, i + 1);
                assert!((pool.phase[j] - pool.phase[i] - 1e-3).abs() < 1e-6);
            }
        }
    }
    let mut strided = tiny();
    strided.run.target_subset = TargetSubset::Strided;
    let (table, pool) = self::pool(&strided);
    let err = contrairl_gpu::irl::registry::build(
        Method::CAirl,
        &CpuBackend::new(),
        &strided,
        &table,
        Some(&pool),
    )
    .err()
    .expect("a strided subset has no transitions")
    .to_string();
    assert!(
        err.contains("consecutive") && err.contains("prefix"),
        "{err}"
    );
}

const OBS: usize = 5;
const CONTEXTS: usize = 3;
const PER: usize = 4;

/// Small nets without the gradient penalty ([`penalised`] adds it).
fn small_config() -> CAirlConfig {
    CAirlConfig {
        reward_hidden: vec![7, 6],
        hyper_hidden: vec![4],
        shaping_hidden: vec![6, 5],
        lambda_gp: 0.0,
        ..CAirlConfig::default()
    }
}

fn disc<B: Backend>(b: &B) -> Discriminator<B> {
    disc_of(b, &small_config())
}

/// [`small_config`] with a gradient penalty λ_GP on g, and g sharper than its init so that
/// ‖∇ₛ g‖ is on both sides of 1.
fn penalised<B: Backend>(b: &B, lambda_gp: f32) -> Discriminator<B> {
    let config = CAirlConfig {
        lambda_gp,
        ..small_config()
    };
    let mut d = disc_of(b, &config);
    let p: Vec<f32> = b
        .read(&d.g.trunk.params)
        .unwrap()
        .iter()
        .map(|w| 3.0 * w)
        .collect();
    b.write(&mut d.g.trunk.params, &p).unwrap();
    d.sync(b).unwrap();
    d
}

fn disc_of<B: Backend>(b: &B, config: &CAirlConfig) -> Discriminator<B> {
    // joint one-hot descriptors of 3 contexts
    let mut desc = vec![0.0; CONTEXTS * CONTEXTS];
    for k in 0..CONTEXTS {
        desc[k * CONTEXTS + k] = 1.0;
    }
    Discriminator::new(b, config, 0.9, OBS, &desc, CONTEXTS, PER, 3, 17).unwrap()
}

/// A batch of `2 · PER · CONTEXTS` rows, every third learner row terminated.
fn random_batch() -> DiscBatch {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let rows = 2 * PER * CONTEXTS;
    let mut x = || (0..rows * OBS).map(|_| rng.gen_range(-1.5..1.5)).collect();
    DiscBatch {
        states: x(),
        next_states: x(),
        terminated: (0..rows)
            .map(|i| i % (2 * PER) >= PER && i % 3 == 0)
            .collect(),
        alpha: (0..PER * CONTEXTS)
            .map(|_| rng.gen_range(0.0..1.0))
            .collect(),
    }
}

/// dL/dθ of the BCE on the shaped logit against central differences, for the hypernetwork,
/// g's trunk and the shaping nets (whose parameters enter through h(s) and h(s′)).
#[test]
fn loss_gradient_matches_finite_differences() {
    let cpu = CpuBackend::new();
    let l = check_loss_gradient(disc(&cpu));
    assert_eq!(l.penalty, 0.0);
}

/// The same with the gradient penalty on g (λ_GP = 10): the penalty's double backprop
/// through the trunk and, via the gathered layer's table, the hypernetwork.
#[test]
fn penalised_loss_gradient_matches_finite_differences() {
    let cpu = CpuBackend::new();
    let l = check_loss_gradient(penalised(&cpu, 10.0));
    assert!(l.penalty > 0.01, "{l:?}");
    // the same nets without the penalty: the same BCE, the penalty alone is added
    let lp = penalised(&cpu, 0.0)
        .loss_and_grads(&cpu, &random_batch())
        .unwrap();
    assert_eq!(
        (lp.expert, lp.learner, lp.penalty),
        (l.expert, l.learner, 0.0)
    );
    assert_eq!(l.total(), lp.total() + l.penalty);
}

/// dL/dθ of `d` on [`random_batch`] against central differences of every part; the losses.
fn check_loss_gradient(mut d: Discriminator<CpuBackend>) -> DiscLosses {
    let cpu = CpuBackend::new();
    let batch = random_batch();
    assert!(batch.terminated.iter().any(|&t| t));
    let losses = d.loss_and_grads(&cpu, &batch).unwrap();
    let grads = [
        d.g.input.ctx.grads.clone(),
        d.g.trunk.grads.clone(),
        d.h.grads.clone(),
    ];
    fn param(d: &mut Discriminator<CpuBackend>, part: usize) -> &mut Vec<f32> {
        match part {
            0 => &mut d.g.input.ctx.params,
            1 => &mut d.g.trunk.params,
            _ => &mut d.h.params,
        }
    }
    let h = 1e-2f32;
    let mut checked = 0;
    for (part, g) in grads.iter().enumerate() {
        for j in (0..g.len()).step_by((g.len() / 8).max(1)) {
            let mut eval = |delta: f32| {
                param(&mut d, part)[j] += delta;
                d.sync(&cpu).unwrap();
                let l = d.loss_and_grads(&cpu, &batch).unwrap().total();
                param(&mut d, part)[j] -= delta;
                d.sync(&cpu).unwrap();
                l as f64
            };
            let fd = (eval(h) - eval(-h)) / (2.0 * h as f64);
            assert_close32(
                &format!("part {part} param {j}"),
                &[g[j]],
                &[fd as f32],
                TOL_FD,
            );
            checked += 1;
        }
    }
    assert!(checked >= 24, "{checked}");
    losses
}

#[test]
fn losses_gradients_and_rewards_match_between_backends() {
    let Some(gpu) = software_or_skip() else {
        return;
    };
    let cpu = CpuBackend::new();
    let batch = random_batch();
    let (mut dc, mut dg) = (disc(&cpu), disc(&gpu));
    let lc = dc.loss_and_grads(&cpu, &batch).unwrap();
    let lg = dg.loss_and_grads(&gpu, &batch).unwrap();
    assert_close32(
        "losses",
        &[lg.expert, lg.learner],
        &[lc.expert, lc.learner],
        TOL_LOSS,
    );
    // with the gradient penalty on g
    let (mut pc, mut pg) = (penalised(&cpu, 10.0), penalised(&gpu, 10.0));
    let (lpc, lpg) = (
        pc.loss_and_grads(&cpu, &batch).unwrap(),
        pg.loss_and_grads(&gpu, &batch).unwrap(),
    );
    assert_close32("penalty", &[lpg.penalty], &[lpc.penalty], TOL_LOSS);
    for (what, c, g) in [
        (
            "penalised hyper grads",
            &pc.g.input.ctx.grads,
            &pg.g.input.ctx.grads,
        ),
        (
            "penalised trunk grads",
            &pc.g.trunk.grads,
            &pg.g.trunk.grads,
        ),
    ] {
        assert_close32(what, &gpu.read(g).unwrap(), c, TOL_GRAD);
    }
    for (what, c, g) in [
        ("hyper grads", &dc.g.input.ctx.grads, &dg.g.input.ctx.grads),
        ("trunk grads", &dc.g.trunk.grads, &dg.g.trunk.grads),
        ("shaping grads", &dc.h.grads, &dg.h.grads),
    ] {
        assert_close32(what, &gpu.read(g).unwrap(), c, TOL_GRAD);
    }
    dc.update(&cpu, &batch).unwrap();
    dg.update(&gpu, &batch).unwrap();
    // 11 rows: not a multiple of the inference pass (9 rows) or of a context's block (3)
    let n = 11;
    let states = &batch.states[..n * OBS];
    let ctx: Vec<u32> = (0..n).map(|i| (i % 5 % CONTEXTS) as u32).collect();
    let (gc, gg) = (
        dc.reward_g(&cpu, states, &ctx).unwrap(),
        dg.reward_g(&gpu, states, &ctx).unwrap(),
    );
    assert_close32("g", &gg, &gc, TOL_GRAD);
    let (hc, hg) = (
        dc.shaping(&cpu, states, &ctx).unwrap(),
        dg.shaping(&gpu, states, &ctx).unwrap(),
    );
    assert_close32("h", &hg, &hc, TOL_GRAD);
}

#[test]
fn config_errors_name_the_key() {
    assert_config_errors_name_the_key(&[
        (
            "[c_airl]\nupdates_per_epoch = 0\n",
            "c_airl.updates_per_epoch",
        ),
        ("[c_airl]\nlr = 2.0\n", "c_airl.lr"),
        ("[c_airl]\nstate_noise = -0.1\n", "c_airl.state_noise"),
        ("[c_airl]\nstate_noise = nan\n", "c_airl.state_noise"),
        ("[c_airl]\nlambda_gp = -1.0\n", "c_airl.lambda_gp"),
        ("[c_airl]\nreward_hidden = []\n", "c_airl.reward_hidden"),
    ]);
}
