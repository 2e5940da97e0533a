//! A learning check per method: on the shipped Swimmer demos, each reward learner with its
//! default settings (the quick preset, no section of its own) gets one epoch's
//! reward-learning phase on the expert pool against uniform-random-policy experience, and
//! its reward must then tell expert steps from fresh uniform-random ones (rank AUC well above
//! chance over the contexts, none below it). A default that under-fits within its steps per epoch
//! fails here before anyone spends hours of `train` on it.

use contrairl_gpu::algo::episodes::record_uniform;
use contrairl_gpu::algo::sac::replay::{ReplayBuffer, Transition};
use contrairl_gpu::data::demos::{load_dir, Trajectory};
use contrairl_gpu::engine::CpuBackend;
use contrairl_gpu::envs::{phase_of_step, ContextTable, Env};
use contrairl_gpu::irl::eval::LearnedScorer;
use contrairl_gpu::irl::method::{EpochData, Method};
use contrairl_gpu::irl::registry;

use crate::common::{config, demos, pool};

/// Uniform-random episodes per context the reward learner sees as learner experience, and
/// as many fresh ones it is tested on.
const EPISODES: usize = 2;

/// `P(r_expert > r_random)` over every pair of steps (ties count half): the rank AUC.
fn auc(expert: &[f32], random: &[f32]) -> f64 {
    let mut sorted = random.to_vec();
    sorted.sort_by(f32::total_cmp);
    let mut wins = 0.0;
    for &e in expert {
        let below = sorted.partition_point(|&r| r < e);
        let equal = sorted[below..].partition_point(|&r| r <= e);
        wins += below as f64 + 0.5 * equal as f64;
    }
    wins / (expert.len() * random.len()) as f64
}

fn uniform(table: &ContextTable, context: usize, seed: u64) -> Vec<Trajectory> {
    let model = Env::load_model(table.env).unwrap();
    let c = &table.contexts[context];
    let make = |s: u64| Env::for_context(table, c, model.clone(), s);
    record_uniform(&make, EPISODES, seed).unwrap()
}

/// A replay buffer holding `trajectories` (Swimmer never terminates; each ends truncated).
fn replay(obs_dim: usize, act_dim: usize, trajectories: &[Trajectory]) -> ReplayBuffer {
    let mut rb = ReplayBuffer::new(obs_dim, act_dim, 1 << 16);
    for tr in trajectories {
        let obs: Vec<f64> = tr.obs.iter().map(|&x| x as f64).collect();
        for t in 0..tr.len() {
            rb.push(&Transition {
                obs: &obs[t * obs_dim..(t + 1) * obs_dim],
                action: &tr.actions[t * act_dim..(t + 1) * act_dim],
                reward: tr.rewards[t],
                next_obs: &obs[(t + 1) * obs_dim..(t + 2) * obs_dim],
                terminated: false,
                truncated: t + 1 == tr.len(),
                next_phase: phase_of_step(t + 1),
            });
        }
    }
    rb
}

/// The rank AUC of every context after one reward-learning epoch of `method`'s defaults:
/// the steps of the context's first demo trajectory (a source's is in the pool, a target's
/// beyond its prefix is not) against fresh uniform-random episodes.
fn aucs_after_one_epoch(method: Method) -> Vec<f64> {
    aucs_after_one_epoch_of(method, "")
}

/// [`aucs_after_one_epoch`] with `toml` over the defaults (e.g. one key of the method's section).
fn aucs_after_one_epoch_of(method: Method, toml: &str) -> Vec<f64> {
    let config = config(toml);
    let (table, pool) = pool(&config);
    let b = CpuBackend::new();
    let mut model = registry::build(method, &b, &config, &table, Some(&pool)).unwrap();
    let (o, a) = (table.env.obs_dim(), table.env.action_dim());
    let buffers: Vec<ReplayBuffer> = (0..table.contexts.len())
        .map(|k| replay(o, a, &uniform(&table, k, 100 + k as u64)))
        .collect();
    let contexts: Vec<(u32, u32)> = table
        .contexts
        .iter()
        .map(|c| (c.dynamics as u32, c.goal as u32))
        .collect();
    let data = EpochData {
        epoch: 1,
        seed: config.run.seed,
        pool: &pool,
        buffers: &buffers,
        contexts: &contexts,
    };
    model.learn(&b, &data).unwrap();
    let sets = load_dir(&demos(), &table).unwrap();
    table
        .contexts
        .iter()
        .map(|c| {
            let expert_trajectory = &sets[c.id].trajectories[0];
            let mut scorer = LearnedScorer {
                b: &b,
                model: model.as_mut(),
                norm: &pool.norm,
                table: &table,
            };
            let mut rewards = |obs: &[f32]| scorer.rewards(obs, c).unwrap();
            let expert = rewards(&expert_trajectory.obs);
            let random: Vec<f32> = uniform(&table, c.id, 900 + c.id as u64)
                .iter()
                .flat_map(|tr| rewards(&tr.obs))
                .collect();
            auc(&expert, &random)
        })
        .collect()
}

/// Every context's AUC at least `floor` (chance: 0.5), their mean at least `mean`.
fn assert_separates(method: Method, floor: f64, mean: f64) {
    let aucs = aucs_after_one_epoch(method);
    let m = aucs.iter().sum::<f64>() / aucs.len() as f64;
    eprintln!("{method}: rank AUC per context {aucs:.3?}, mean {m:.3}");
    assert!(
        m >= mean && aucs.iter().all(|&x| x >= floor),
        "{method} with its defaults does not tell expert from uniform-random steps after one epoch: AUC per context {aucs:.3?} (mean {m:.3}; want every one ≥ {floor} and the mean ≥ {mean})"
    );
}

#[test]
fn auc_counts_ranks_and_ties() {
    assert_eq!(auc(&[2.0, 3.0], &[1.0]), 1.0);
    assert_eq!(auc(&[0.0], &[1.0, 2.0]), 0.0);
    assert_eq!(auc(&[1.0], &[1.0]), 0.5);
    assert_eq!(auc(&[2.0], &[1.0, 2.0, 3.0]), 0.5);
}

#[test]
fn contrairl_learns_to_separate_in_one_epoch() {
    assert_separates(Method::Contrairl, 0.5, 0.8);
}

#[test]
fn c_airl_learns_to_separate_in_one_epoch() {
    assert_separates(Method::CAirl, 0.5, 0.8);
}

/// Measured, not checked: C-AIRL's one-epoch AUCs under gradient penalties of several
/// weights (`c_airl.lambda_gp`; docs/experiments/baseline-tuning.md). Run with
/// `--include-ignored --nocapture`.
#[test]
#[ignore = "a measurement: prints C-AIRL's AUCs per gradient-penalty weight"]
fn c_airl_separation_under_gradient_penalties() {
    for lambda in [0.0, 1.0, 3.0, 10.0] {
        let aucs = aucs_after_one_epoch_of(
            Method::CAirl,
            &format!("[c_airl]\nlambda_gp = {lambda:.1}\n"),
        );
        let m = aucs.iter().sum::<f64>() / aucs.len() as f64;
        eprintln!("c-airl lambda_gp = {lambda}: rank AUC per context {aucs:.3?}, mean {m:.3}");
    }
}

/// Measured: the paper table's budget (10 critic, VAE and reward steps at 3e-4) mean AUC
/// 0.58; the defaults the gate selected (50 of each at 1e-3, 0.67 of the oracle in
/// distribution) 0.70, one context at 0.25: the check does not hold for TraIRL yet
/// (`docs/experiments/baseline-tuning.md`). `cargo test -- --ignored` runs it.
#[test]
#[ignore = "TraIRL's gated defaults reach mean AUC 0.70 in one epoch, one context 0.25: see docs/experiments/baseline-tuning.md"]
fn trairl_learns_to_separate_in_one_epoch() {
    assert_separates(Method::Trairl, 0.5, 0.8);
}

/// Measured: the paper table's feature budget (10 steps at 5e-4) mean AUC 0.63 with the SAC
/// actor's reward (one context at 0.16), 0.38 with the TD3 learner's; the gate's selection
/// (SAC, 250 steps at 1e-3) 0.84, lowest 0.55 (`docs/experiments/baseline-tuning.md`).
#[test]
fn sfm_learns_to_separate_in_one_epoch() {
    assert_separates(Method::Sfm, 0.5, 0.8);
}
