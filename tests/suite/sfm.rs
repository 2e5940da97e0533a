//! SFM (the paper's successor-feature-matching baseline) on the shipped
//! Swimmer demos: a tiny CPU run that writes the run directory, resumes bit for bit and whose
//! reward-check works; a tiny run on the software adapter; a mismatched method refused; config
//! errors naming the key. And its pieces: central
//! finite differences of every backward SFM adds — the base features' BCE discriminator loss
//! (hyper input layer, tanh trunk, √d-scaled L2 normalisation, head), the twin SF TD loss and
//! the actor's semi-gradient SF-gap objective (with a check that the bootstrapped next-state
//! term carries no gradient); the learner's save/load round trip; and the CPU backend against
//! the software adapter at shapes that do not tile evenly.

use rand::{Rng, SeedableRng};

use contrairl_gpu::data::checkpoint::Checkpoint;
use contrairl_gpu::engine::nn::InContext;
use contrairl_gpu::engine::testing::{assert_close, software_or_skip, Tol};
use contrairl_gpu::engine::{Backend, CpuBackend};
use contrairl_gpu::irl::config::TrainConfig;
use contrairl_gpu::irl::eval::metrics::read_rows;
use contrairl_gpu::irl::method::Method;
use contrairl_gpu::irl::methods::sfm::features::{FeaturePart, Features};
use contrairl_gpu::irl::methods::sfm::learner::{SfBatch, SfLearner};
use contrairl_gpu::irl::methods::sfm::{SfmActor, SfmConfig};
use contrairl_gpu::irl::run::{train_new, Quiet};

use crate::common::{
    assert_config_errors_name_the_key, assert_not_resumed_as, assert_one_short_epoch,
    assert_other_methods_refused, assert_resume_matches, assert_run_files, cli, config, spec,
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
[sfm]
feature_batch = 48
feature_updates = 3
feature_hidden = [16, 16]
features = 8
"#;

/// The tiny run with SFM's own TD3 learner.
fn tiny() -> TrainConfig {
    config(&format!(
        "{TINY}actor = \"td3\"\nsf_hidden = [16, 16]\nactor_hidden = [16, 16]\n"
    ))
}

const PARTS: [&str; 4] = ["loss_features", "loss_sf", "loss_actor", "sf_gap"];

#[test]
fn tiny_sfm_run_writes_resumes_and_inspects() {
    let cpu = CpuBackend::new();
    let dir = tempfile::tempdir().unwrap();
    let (full, split) = (dir.path().join("full"), dir.path().join("split"));
    let md = train_new(&cpu, &full, &spec(Method::Sfm), &tiny(), &mut Quiet).unwrap();
    assert!(
        md.contains("# SFM on swimmer") && md.contains("Target contexts"),
        "{md}"
    );
    assert_run_files(&full);
    let rows = read_rows(&full.join("metrics.jsonl")).unwrap();
    assert_eq!(rows.len(), 2 * 6);
    for r in &rows {
        assert!(r.loss_total.is_finite(), "{r:?}");
        for p in PARTS {
            assert!(r.losses[p].is_finite(), "{p}: {r:?}");
        }
        assert!(r.losses["loss_features"] > 0.0);
        assert!(r.learned_return.is_finite() && r.train_reward.is_finite());
    }
    // the second epoch reports the SF statistics of the first epoch's policy phase
    assert!(rows
        .iter()
        .any(|r| r.epoch == 2 && r.losses["loss_sf"] > 0.0));
    let csv = std::fs::read_to_string(full.join("metrics.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.contains(&format!(",loss_total,{},pearson_r_epoch", PARTS.join(","))),
        "{header}"
    );
    let back = TrainConfig::parse(
        &std::fs::read_to_string(full.join("config.toml")).unwrap(),
        "config.toml",
    )
    .unwrap();
    assert_eq!(back, tiny());

    // resume equals no interruption, bit for bit
    assert_resume_matches(&cpu, &full, &split, &spec(Method::Sfm), &tiny());

    // reward-check reads SFM's implied reward
    let (code, out, err) = cli(&["reward-check", "--episodes", "1", "--run"], &[&full]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("(SFM)")
            && out.contains("swimmer/joint-2/backward")
            && out.contains("Pearson r"),
        "{out}"
    );

    // every other method is refused, by reward-check and by --resume
    assert_other_methods_refused(&full, dir.path(), Method::Sfm);
}

/// `sfm.actor = "sac"`: SAC trains on SFM's implied reward. The feature gap is measured, the
/// TD3 statistics stay 0, the checkpoint holds the learner's mean features and no TD3
/// networks, a resume is bit for bit, and a config that says `td3` is refused on resume.
#[test]
fn tiny_sfm_run_with_the_sac_actor_trains_sac_and_resumes() {
    let cpu = CpuBackend::new();
    let dir = tempfile::tempdir().unwrap();
    let (full, split) = (dir.path().join("full"), dir.path().join("split"));
    let sac = config(&format!("{TINY}actor = \"sac\"\nlearner_rows = 64\n"));
    let md = train_new(&cpu, &full, &spec(Method::Sfm), &sac, &mut Quiet).unwrap();
    assert!(md.contains("# SFM on swimmer"), "{md}");
    let rows = read_rows(&full.join("metrics.jsonl")).unwrap();
    assert_eq!(rows.len(), 2 * 6);
    for r in &rows {
        assert!(r.losses["loss_features"] > 0.0, "{r:?}");
        assert!(r.losses["sf_gap"] > 0.0, "{r:?}");
        assert_eq!((r.losses["loss_sf"], r.losses["loss_actor"]), (0.0, 0.0));
        assert!(r.train_reward.is_finite() && r.learned_return.is_finite());
    }
    // the reward SAC trained on in epoch 2 is the unit direction's: |r| ≤ √d (d = 8)
    assert!(rows
        .iter()
        .filter(|r| r.epoch == 2)
        .all(|r| r.train_reward != 0.0 && r.train_reward.abs() <= 8f64.sqrt() + 1e-4));
    let ck = Checkpoint::load(&full.join("checkpoints/reward.safetensors")).unwrap();
    assert!(ck.tensors.contains_key("sfm.learner_mean"));
    assert!(!ck.tensors.keys().any(|k| k.starts_with("sfm.actor")));
    assert_resume_matches(&cpu, &full, &split, &spec(Method::Sfm), &sac);

    // the same checkpoint under a td3 config is refused, naming the key
    let path = full.join("config.toml");
    let recorded = std::fs::read_to_string(&path).unwrap();
    std::fs::write(
        &path,
        recorded.replace("actor = \"sac\"", "actor = \"td3\""),
    )
    .unwrap();
    let err = contrairl_gpu::irl::run::resume(&cpu, &full, Some(3), &mut Quiet)
        .expect_err("a td3 config over a sac checkpoint must be refused")
        .to_string();
    assert!(err.contains("sfm.actor") && err.contains("sac"), "{err}");
}

/// The same run on the software adapter, one short epoch.
#[test]
fn tiny_sfm_run_on_the_software_adapter() {
    let Some(b) = software_or_skip() else { return };
    assert_one_short_epoch(&b, Method::Sfm, &tiny(), "# SFM on swimmer");
}

/// A TraIRL run directory (its first epoch not finished) is not resumed as SFM.
#[test]
fn a_trairl_run_is_not_resumed_as_sfm() {
    assert_not_resumed_as(Method::Trairl, Method::Sfm, &tiny());
}

#[test]
fn config_errors_name_the_key() {
    assert_config_errors_name_the_key(&[
        ("[sfm]\nfeatures = 0\n", "sfm.features"),
        ("[sfm]\ngamma = 1.0\n", "sfm.gamma"),
        ("[sfm]\nsf_lr = nan\n", "sfm.sf_lr"),
        ("[sfm]\nnoise_clip = -0.5\n", "sfm.noise_clip"),
        ("[sfm]\npolicy_delay = 0\n", "sfm.policy_delay"),
        ("[sfm]\nactor_hidden = []\n", "sfm.actor_hidden"),
        ("[sfm]\nema = 1.0\n", "sfm.ema"),
        ("[sfm]\ntarget_noize = 0.2\n", "target_noize"),
        ("[sfm]\nactor = \"sac\"\nbatch = 64\n", "sfm.batch"),
        ("[sfm]\nsf_hidden = [64, 64]\n", "sfm.sf_hidden"),
        (
            "[sfm]\nactor = \"td3\"\nlearner_rows = 64\n",
            "sfm.learner_rows",
        ),
        ("[sfm]\nactor = \"ppo\"\n", "expected `td3` or `sac`"),
        ("[sfm]\nlearner_rows = 0\n", "sfm.learner_rows"),
        ("[sfm]\nstate_noise = -0.3\n", "sfm.state_noise"),
    ]);
}

/// Central differences of f32 losses (step given per test).
const TOL_FD: Tol = Tol {
    rel: 3e-2,
    abs: 3e-3,
};
/// Losses and gradients between backends (f32 GEMMs, different accumulation orders).
const TOL_LOSS: Tol = Tol {
    rel: 1e-4,
    abs: 1e-5,
};
const TOL_GRAD: Tol = Tol {
    rel: 2e-3,
    abs: 2e-5,
};

const OBS: usize = 5;
const ACT: usize = 3;
const CONTEXTS: usize = 3;
/// Rows per model: not a multiple of any workgroup size.
const PER: usize = 7;

fn small_config() -> SfmConfig {
    SfmConfig {
        feature_hidden: vec![6, 5],
        hyper_hidden: vec![4],
        features: 3,
        sf_hidden: vec![7, 6],
        actor_hidden: vec![6],
        // a short horizon so that ψ stays O(1) and every term weighs in the checks
        gamma: 0.7,
        actor: SfmActor::Td3,
        ..SfmConfig::default()
    }
}

fn descriptors() -> Vec<f32> {
    let mut desc = vec![0.0; CONTEXTS * CONTEXTS];
    for k in 0..CONTEXTS {
        desc[k * CONTEXTS + k] = 1.0;
    }
    desc
}

/// `2 · PER · CONTEXTS` states: expert rows first (label 1), learner rows after (label 0).
fn feature_batch() -> (Vec<f32>, Vec<u32>, Vec<f32>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let rows = 2 * PER * CONTEXTS;
    let states = (0..rows * OBS).map(|_| rng.gen_range(-1.5..1.5)).collect();
    let groups = (0..rows).map(|i| ((i / PER) % CONTEXTS) as u32).collect();
    let labels = (0..rows)
        .map(|i| if i < rows / 2 { 1.0 } else { 0.0 })
        .collect();
    (states, groups, labels)
}

fn features<B: Backend>(b: &B, config: &SfmConfig) -> Features<B> {
    Features::new(b, config, OBS, CONTEXTS, CONTEXTS, 2 * PER * CONTEXTS, 31).unwrap()
}

fn learner<B: Backend>(b: &B, config: &SfmConfig) -> SfLearner<B> {
    SfLearner::new(b, config, OBS, ACT, PER, 2, &[11, 12, 13]).unwrap()
}

fn sf_batch(config: &SfmConfig, terminated_every: usize) -> SfBatch {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let rows = CONTEXTS * PER;
    let mut u = |n: usize, lo: f32, hi: f32| -> Vec<f32> {
        (0..n).map(|_| rng.gen_range(lo..hi)).collect()
    };
    SfBatch {
        obs: u(rows * OBS, -1.5, 1.5),
        next_obs: u(rows * OBS, -1.5, 1.5),
        actions: u(rows * ACT, -1.0, 1.0),
        phi: u(rows * config.features, -1.0, 1.0),
        noise: u(rows * ACT, -2.0, 2.0),
        terminated: (0..rows).map(|i| i % terminated_every == 0).collect(),
    }
}

/// Checks `grads` against central differences of `loss` in parameter `j` of `params`.
fn check(
    what: &str,
    grads: &[f32],
    h: f32,
    params: &mut dyn FnMut(usize, f32),
    loss: &mut dyn FnMut() -> f64,
) {
    let (mut got, mut want) = (Vec::new(), Vec::new());
    for (j, &g) in grads.iter().enumerate() {
        params(j, h);
        let up = loss();
        params(j, -2.0 * h);
        let down = loss();
        params(j, h);
        got.push(g);
        want.push((up - down) / (2.0 * h as f64));
    }
    assert_close(what, &got, &want, TOL_FD);
    assert!(
        want.iter().any(|w| w.abs() > 1e-3),
        "{what}: every derivative is ~0"
    );
}

/// The BCE discriminator loss through the head, φ = √d x/‖x‖, the tanh trunk and the
/// hyper-generated input layer, against central differences of every parameter.
#[test]
fn feature_discriminator_loss_gradient_matches_finite_differences() {
    let cpu = CpuBackend::new();
    let config = small_config();
    let mut f = features(&cpu, &config);
    let (states, groups, labels) = feature_batch();
    let desc = descriptors();
    let loss = f
        .loss_and_grads(&cpu, InContext::new(&desc, &states, &groups), &labels)
        .unwrap();
    assert!(loss > 0.0);
    // φ has norm √d on every row
    let phi = f.phi().clone();
    for row in phi.chunks_exact(config.features) {
        let n: f32 = row.iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!((n - (config.features as f32).sqrt()).abs() < 1e-4, "{n}");
    }
    for part in FeaturePart::ALL {
        let grads = f.grads(part).clone();
        let f = std::cell::RefCell::new(&mut f);
        check(
            &format!("{part:?}"),
            &grads,
            1e-2,
            &mut |j, dv| f.borrow_mut().params_mut(part)[j] += dv,
            &mut || {
                f.borrow_mut()
                    .loss_and_grads(&cpu, InContext::new(&desc, &states, &groups), &labels)
                    .unwrap() as f64
            },
        );
    }
}

/// L_ψ = Σ_twins mean (ψ(s,a) − y)² with the twin-mean target from the frozen targets,
/// against central differences of both critics (summed over the models).
#[test]
fn sf_td_loss_gradient_matches_finite_differences() {
    let cpu = CpuBackend::new();
    let config = small_config();
    let mut l = learner(&cpu, &config);
    let batch = sf_batch(&config, 3);
    l.sf_loss_and_grads(&cpu, &batch).unwrap();
    for k in 0..2 {
        let grads = l.psi[k].grads.clone();
        let l = std::cell::RefCell::new(&mut l);
        check(
            &format!("psi{k}"),
            &grads,
            1e-3,
            &mut |j, dv| l.borrow_mut().psi[k].params[j] += dv,
            &mut || {
                let losses = l.borrow_mut().sf_loss_and_grads(&cpu, &batch).unwrap();
                losses.iter().map(|&x| x as f64).sum()
            },
        );
    }
}

/// The actor's semi-gradient objective (1−γ)² wᵀ(ψ^E − ψ̂^π) with w fixed, against central
/// differences of every actor parameter (summed over the models). The bootstrapped term
/// γ ψ̄₁(s′, π(s′)) carries no gradient by design, so the finite differences run with every
/// transition terminal; a second check shows the gradient ignores s′ when it is not.
#[test]
fn actor_gap_objective_gradient_matches_finite_differences() {
    let cpu = CpuBackend::new();
    let config = small_config();
    let d = config.features;
    let mut l = learner(&cpu, &config);
    let batch = sf_batch(&config, 1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let w: Vec<f64> = (0..CONTEXTS * d)
        .map(|_| rng.gen_range(-2.0..2.0))
        .collect();
    let expert: Vec<f64> = (0..CONTEXTS * d)
        .map(|_| rng.gen_range(-2.0..2.0))
        .collect();
    let mut fixed = |_: &[f64]| (w.clone(), expert.clone());
    let before = l.psi[0].grads.clone();
    l.actor_objective_and_grads(&cpu, &batch, &mut fixed)
        .unwrap();
    assert_eq!(
        l.psi[0].grads, before,
        "the actor step leaves ψ's gradients"
    );
    let grads = l.actor.grads.clone();
    {
        let l = std::cell::RefCell::new(&mut l);
        check(
            "actor",
            &grads,
            1e-3,
            &mut |j, dv| l.borrow_mut().actor.params[j] += dv,
            &mut || {
                let obj = l
                    .borrow_mut()
                    .actor_objective_and_grads(&cpu, &batch, &mut fixed)
                    .unwrap();
                obj.iter().sum()
            },
        );
    }
    // not terminal: other next states change ψ̂^π (the value), not the gradient
    let mut open = sf_batch(&config, usize::MAX);
    l.actor_objective_and_grads(&cpu, &open, &mut fixed)
        .unwrap();
    let g1 = l.actor.grads.clone();
    let v1 = l
        .actor_objective_and_grads(&cpu, &open, &mut fixed)
        .unwrap();
    open.next_obs.iter_mut().for_each(|x| *x = -*x);
    let v2 = l
        .actor_objective_and_grads(&cpu, &open, &mut fixed)
        .unwrap();
    assert_eq!(l.actor.grads, g1);
    assert_ne!(v1, v2);
}

/// A few updates on one batch lower its SF loss; save → load into a fresh learner continues
/// bit for bit.
#[test]
fn learner_updates_and_resumes_bit_for_bit() {
    let cpu = CpuBackend::new();
    let config = small_config();
    let d = config.features;
    let mut l = learner(&cpu, &config);
    let batch = sf_batch(&config, 4);
    let expert = vec![1.0; CONTEXTS * d];
    let first = l.update(&cpu, &batch, &expert).unwrap();
    assert!(
        first.actor_objective.is_none(),
        "the actor waits for the delay"
    );
    for _ in 0..40 {
        l.update(&cpu, &batch, &expert).unwrap();
    }
    let later = l.update(&cpu, &batch, &expert).unwrap();
    let sum = |v: &[f32]| v.iter().sum::<f32>();
    assert!(
        sum(&later.sf_loss) < sum(&first.sf_loss),
        "{:?} → {:?}",
        first.sf_loss,
        later.sf_loss
    );
    let mut ck = Checkpoint::default();
    l.save(&cpu, &mut ck, "sfm.").unwrap();
    let mut r = learner(&cpu, &config);
    r.load(&cpu, &ck, "sfm.").unwrap();
    for _ in 0..3 {
        let a = l.update(&cpu, &batch, &expert).unwrap();
        let b = r.update(&cpu, &batch, &expert).unwrap();
        assert_eq!(a, b);
    }
    assert_eq!(l.actor.params, r.actor.params);
    assert_eq!(l.direction(&expert), r.direction(&expert));
}

/// The exported actor (SAC's deterministic policy form, used by evaluation, the probe and the
/// policy checkpoints) acts as the learner's own π_m, for every model.
#[test]
fn exported_policy_acts_as_the_actor() {
    use contrairl_gpu::algo::sac::obs_norm::ObsNorm;
    use contrairl_gpu::algo::sac::SacPolicy;
    let cpu = CpuBackend::new();
    let config = small_config();
    let mut l = learner(&cpu, &config);
    // trained a little, so that the weights are not the init
    let batch = sf_batch(&config, 4);
    for _ in 0..4 {
        l.update(&cpu, &batch, &vec![1.0; CONTEXTS * config.features])
            .unwrap();
    }
    let obs: Vec<f32> = batch.obs[..CONTEXTS * 2 * OBS].to_vec();
    let (acts, _) = l.policy_sf(&cpu, &obs, 2).unwrap();
    for m in 0..CONTEXTS {
        let (spec, params) = l.sac_head(&cpu, m).unwrap();
        let p = SacPolicy {
            spec,
            params,
            obs_norm: ObsNorm::new(OBS, 10.0, false),
            ctrl_range: vec![(-1.0, 1.0); ACT],
        };
        for i in 0..2 {
            let row = (m * 2 + i) * OBS;
            let x: Vec<f64> = obs[row..row + OBS].iter().map(|&v| v as f64).collect();
            let mut a = vec![0.0f32; ACT];
            p.act(&x, &mut a);
            let want: Vec<f64> = acts[(m * 2 + i) * ACT..(m * 2 + i + 1) * ACT]
                .iter()
                .map(|&v| v as f64)
                .collect();
            assert_close(&format!("model {m} row {i}"), &a, &want, TOL_LOSS);
        }
    }
}

/// The feature loss and gradients, φ, and the learner's losses, objective and gradients on
/// the CPU backend and the software adapter.
#[test]
fn features_and_learner_match_between_backends() {
    let Some(gpu) = software_or_skip() else {
        return;
    };
    let cpu = CpuBackend::new();
    let config = small_config();
    let d = config.features;
    let (states, groups, labels) = feature_batch();
    let desc = descriptors();
    let mut fc = features(&cpu, &config);
    let mut fg = features(&gpu, &config);
    let (dg, sg, gg) = (
        gpu.upload(&desc).unwrap(),
        gpu.upload(&states).unwrap(),
        gpu.upload_u32(&groups).unwrap(),
    );
    let lc = fc
        .loss_and_grads(&cpu, InContext::new(&desc, &states, &groups), &labels)
        .unwrap();
    let lg = fg
        .loss_and_grads(&gpu, InContext::new(&dg, &sg, &gg), &labels)
        .unwrap();
    assert_close("feature loss", &[lg], &[lc as f64], TOL_LOSS);
    let close = |what: &str, g: Vec<f32>, c: &[f32], tol: Tol| {
        assert_close(
            what,
            &g,
            &c.iter().map(|&x| x as f64).collect::<Vec<_>>(),
            tol,
        )
    };
    close("phi", gpu.read(fg.phi()).unwrap(), fc.phi(), TOL_LOSS);
    for part in FeaturePart::ALL {
        close(
            &format!("{part:?} grads"),
            gpu.read(fg.grads(part)).unwrap(),
            fc.grads(part),
            TOL_GRAD,
        );
    }
    let mut lc = learner(&cpu, &config);
    let mut lg = learner(&gpu, &config);
    let batch = sf_batch(&config, 3);
    let (sc, sg) = (
        lc.sf_loss_and_grads(&cpu, &batch).unwrap(),
        lg.sf_loss_and_grads(&gpu, &batch).unwrap(),
    );
    close("sf loss", sg, &sc, TOL_LOSS);
    for k in 0..2 {
        close(
            &format!("psi{k} grads"),
            gpu.read(&lg.psi[k].grads).unwrap(),
            &lc.psi[k].grads,
            TOL_GRAD,
        );
    }
    let w = vec![0.5; CONTEXTS * d];
    let e = vec![-0.25; CONTEXTS * d];
    let mut fixed = |_: &[f64]| (w.clone(), e.clone());
    let oc = lc
        .actor_objective_and_grads(&cpu, &batch, &mut fixed)
        .unwrap();
    let og = lg
        .actor_objective_and_grads(&gpu, &batch, &mut fixed)
        .unwrap();
    let og: Vec<f32> = og.iter().map(|&x| x as f32).collect();
    assert_close("actor objective", &og, &oc, TOL_LOSS);
    close(
        "actor grads",
        gpu.read(&lg.actor.grads).unwrap(),
        &lc.actor.grads,
        TOL_GRAD,
    );
    let obs: Vec<f32> = batch.obs[..CONTEXTS * 2 * OBS].to_vec();
    let (ac, pc) = lc.policy_sf(&cpu, &obs, 2).unwrap();
    let (ag, pg) = lg.policy_sf(&gpu, &obs, 2).unwrap();
    close("policy actions", ag, &ac, TOL_LOSS);
    close("policy sf", pg, &pc, TOL_LOSS);
}
