//! TraIRL (the paper's VAE + WGAN-GP + f-IRL baseline) on the shipped Swimmer demos: a tiny
//! CPU run that writes the run directory, resumes bit for bit and whose reward-check works;
//! a tiny run on the software adapter; a mismatched method refused; config errors naming the
//! key; and central finite differences of the critic loss (the gradient penalty's exact
//! double backprop), the VAE loss and the covariance reward loss (with the clamp active, and
//! into the encoder with `encoder_reward_grad`).

use rand::{Rng, SeedableRng};

use contrairl_gpu::engine::testing::{assert_close, software_or_skip, uniform, Tol};
use contrairl_gpu::engine::CpuBackend;
use contrairl_gpu::irl::config::TrainConfig;
use contrairl_gpu::irl::eval::metrics::read_rows;
use contrairl_gpu::irl::method::Method;
use contrairl_gpu::irl::methods::trairl::{ModelBatch, Nets, Part, TrairlConfig, Trajectories};
use contrairl_gpu::irl::run::{train_new, Quiet};

use crate::common::{
    assert_config_errors_name_the_key, assert_not_resumed_as, assert_one_short_epoch,
    assert_other_methods_refused, assert_resume_matches, assert_run_files, cli, config, spec,
};

/// Central differences of f32 losses with step 1e-2 (second derivatives of tanh nets in the
/// penalty make the truncation error larger than for a plain backward).
const TOL_FD: Tol = Tol {
    rel: 3e-2,
    abs: 3e-3,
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
[trairl]
batch = 48
critic_updates = 3
vae_updates = 3
reward_updates = 3
trajectories = 4
encoder_hidden = [16, 16]
decoder_hidden = [16]
critic_hidden = [16, 16]
reward_hidden = [16, 16]
latent = 4
"#;

fn tiny() -> TrainConfig {
    config(TINY)
}

const PARTS: [&str; 6] = [
    "loss_critic_gap",
    "loss_critic_gp",
    "loss_vae_recon",
    "loss_vae_kl",
    "loss_vae_gap",
    "loss_reward",
];

#[test]
fn tiny_trairl_run_writes_resumes_and_inspects() {
    let cpu = CpuBackend::new();
    let dir = tempfile::tempdir().unwrap();
    let (full, split) = (dir.path().join("full"), dir.path().join("split"));
    let md = train_new(&cpu, &full, &spec(Method::Trairl), &tiny(), &mut Quiet).unwrap();
    assert!(
        md.contains("# TraIRL on swimmer") && md.contains("Target contexts"),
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
        assert!(r.losses["loss_vae_recon"] > 0.0 && r.losses["loss_critic_gp"] >= 0.0);
        assert!(r.learned_return.is_finite());
    }
    let csv = std::fs::read_to_string(full.join("metrics.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.contains(&format!(",loss_total,{},pearson_r_epoch", PARTS.join(","))),
        "{header}"
    );
    // the config written is the one trained, [trairl] included
    let back = TrainConfig::parse(
        &std::fs::read_to_string(full.join("config.toml")).unwrap(),
        "config.toml",
    )
    .unwrap();
    assert_eq!(back, tiny());

    // resume equals no interruption, bit for bit
    assert_resume_matches(&cpu, &full, &split, &spec(Method::Trairl), &tiny());

    // reward-check reads the TraIRL reward
    let (code, out, err) = cli(&["reward-check", "--episodes", "1", "--run"], &[&full]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("(TraIRL)")
            && out.contains("swimmer/joint-2/backward")
            && out.contains("Pearson r"),
        "{out}"
    );

    // every other method is refused, by reward-check and by --resume
    assert_other_methods_refused(&full, dir.path(), Method::Trairl);
}

/// The same run on the software adapter (the backend's kernels with the host pieces between
/// them), one short epoch.
#[test]
fn tiny_trairl_run_on_the_software_adapter() {
    let Some(b) = software_or_skip() else { return };
    assert_one_short_epoch(&b, Method::Trairl, &tiny(), "# TraIRL on swimmer");
}

/// A C-AIRL run directory (its first epoch not finished) is not resumed as TraIRL.
#[test]
fn a_c_airl_run_is_not_resumed_as_trairl() {
    assert_not_resumed_as(Method::CAirl, Method::Trairl, &tiny());
}

#[test]
fn config_errors_name_the_key() {
    assert_config_errors_name_the_key(&[
        ("[trairl]\nlatent = 0\n", "trairl.latent"),
        ("[trairl]\ncritic_hidden = [8, 0]\n", "trairl.critic_hidden"),
        ("[trairl]\nlambda_gp = nan\n", "trairl.lambda_gp"),
        ("[trairl]\nreward_lr = 0.0\n", "trairl.reward_lr"),
        ("[trairl]\nstate_noise = -0.3\n", "trairl.state_noise"),
        ("[trairl]\ntrajectories = 0\n", "trairl.trajectories"),
        ("[trairl]\nreward_clamp = -1.0\n", "trairl.reward_clamp"),
        ("[trairl]\nencoder_hidden = []\n", "trairl.encoder_hidden"),
        // serde names the value and the variants, not the key (as for run.reward)
        (
            "[trairl]\nconditioning = \"both\"\n",
            "`both`, expected one of `joint`",
        ),
        ("[trairl]\nlatnet = 4\n", "latnet"),
    ]);
    let c = TrainConfig::from_file_over("[trairl]\nconditioning = \"none\"\n", "my.toml", "quick")
        .unwrap();
    assert_eq!(
        c.trairl.unwrap().conditioning,
        contrairl_gpu::irl::methods::trairl::Conditioning::None
    );
}

const OBS: usize = 5;
const CONTEXTS: usize = 3;
const PER: usize = 4;
/// Inference rows: not a multiple of any trajectory or context block.
const INFER: usize = 7;

fn small_config() -> TrairlConfig {
    TrairlConfig {
        encoder_hidden: vec![6, 5],
        hyper_hidden: vec![4],
        decoder_hidden: vec![6],
        critic_hidden: vec![7, 6],
        reward_hidden: vec![6, 5],
        latent: 3,
        // every part of L_enc weighs in the check
        lambda_kl: 0.7,
        ..TrairlConfig::default()
    }
}

fn nets(config: &TrairlConfig) -> Nets<CpuBackend> {
    let mut desc = vec![0.0; CONTEXTS * CONTEXTS];
    for k in 0..CONTEXTS {
        desc[k * CONTEXTS + k] = 1.0;
    }
    Nets::new(
        &CpuBackend::new(),
        config,
        OBS,
        &desc,
        CONTEXTS,
        PER,
        INFER,
        10,
        23,
    )
    .unwrap()
}

fn random_batch(latent: usize) -> ModelBatch {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let rows = 2 * PER * CONTEXTS;
    let mut b = ModelBatch {
        states: (0..rows * OBS).map(|_| rng.gen_range(-1.5..1.5)).collect(),
        ..ModelBatch::default()
    };
    b.draw_noise(&mut rng, PER * CONTEXTS, latent);
    b
}

/// Checks `grads` of `part` against central differences of `loss`, at about `per_part`
/// parameters spread over the buffer (every one when it has fewer).
fn check_part(
    cpu: &CpuBackend,
    nets: &mut Nets<CpuBackend>,
    part: Part,
    grads: &[f32],
    per_part: usize,
    h: f32,
    loss: &mut dyn FnMut(&mut Nets<CpuBackend>) -> f32,
) -> usize {
    let mut checked = 0;
    let (mut got, mut want) = (Vec::new(), Vec::new());
    for j in (0..grads.len()).step_by((grads.len() / per_part).max(1)) {
        let mut eval = |n: &mut Nets<CpuBackend>, delta: f32| {
            n.params_mut(part)[j] += delta;
            n.sync(cpu).unwrap();
            let l = loss(n) as f64;
            n.params_mut(part)[j] -= delta;
            n.sync(cpu).unwrap();
            l
        };
        let fd = (eval(nets, h) - eval(nets, -h)) / (2.0 * h as f64);
        got.push(grads[j]);
        want.push(fd);
        checked += 1;
    }
    assert_close(&format!("{part:?}"), &got, &want, TOL_FD);
    assert!(
        want.iter().any(|w| w.abs() > 1e-3),
        "{part:?}: every checked derivative is ~0"
    );
    checked
}

/// L_D = gap + λ_GP P of a batch against central differences of the critic's parameters.
#[test]
fn critic_loss_gradient_matches_finite_differences() {
    let cpu = CpuBackend::new();
    let config = small_config();
    let mut n = nets(&config);
    // a sharper critic so that the penalty is not flat around ‖g‖ ≈ 0
    let p: Vec<f32> = n.critic.params.iter().map(|w| 3.0 * w).collect();
    n.critic.params = p;
    let batch = random_batch(config.latent);
    let l = n.critic_loss_and_grads(&cpu, &batch).unwrap();
    assert!(l.penalty > 0.0 && l.gap.is_finite());
    let grads = n.critic.grads.clone();
    let checked = check_part(&cpu, &mut n, Part::Critic, &grads, 1000, 1e-2, &mut |n| {
        let l = n.critic_loss_and_grads(&cpu, &batch).unwrap();
        l.gap + l.penalty
    });
    assert!(checked > 50, "{checked}");
}

/// L_enc (reparameterised Gaussian + KL, per-context decoders, the W1 gap through the frozen
/// critic) against central differences of the hypernetwork, the encoder trunk and the
/// decoder heads.
#[test]
fn vae_loss_gradient_matches_finite_differences() {
    let cpu = CpuBackend::new();
    let config = small_config();
    let mut n = nets(&config);
    let batch = random_batch(config.latent);
    let l = n.vae_loss_and_grads(&cpu, &batch).unwrap();
    assert!(l.recon > 0.0 && l.kl > 0.0 && l.gap.is_finite(), "{l:?}");
    let critic_before = n.critic.grads.clone();
    let parts = [
        (Part::Hyper, n.encoder.input.ctx.grads.clone()),
        (Part::Trunk, n.encoder.trunk.grads.clone()),
        (Part::Decoders, n.decoders.grads.clone()),
    ];
    assert_eq!(n.critic.grads, critic_before, "the critic is frozen");
    let mut checked = 0;
    for (part, grads) in parts {
        checked += check_part(&cpu, &mut n, part, &grads, 40, 1e-2, &mut |n| {
            n.vae_loss_and_grads(&cpu, &batch).unwrap().total(&config)
        });
    }
    assert!(checked > 80, "{checked}");
}

/// Trajectories of uneven lengths in every context (one of 1 state), states drawn at random.
fn random_trajectories() -> Trajectories {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
    let per_context: [&[usize]; CONTEXTS] = [&[5, 3, 9], &[4, 1], &[6, 2, 2, 3]];
    let mut t = Trajectories::default();
    for (k, lens) in per_context.iter().enumerate() {
        for &len in lens.iter() {
            for _ in 0..len * OBS {
                t.states.push(rng.gen_range(-1.5..1.5));
            }
            t.contexts.extend(std::iter::repeat_n(k as u32, len));
            t.lens.push(len);
            t.context_of.push(k);
        }
    }
    t
}

/// λ_F L_F (f-IRL's covariance, the reward clamped: some rows beyond it) against central
/// differences of the reward's parameters; with `encoder_reward_grad`, of the encoder's too.
#[test]
fn covariance_reward_loss_gradient_matches_finite_differences() {
    let cpu = CpuBackend::new();
    let traj = random_trajectories();
    for joint in [false, true] {
        let mut config = small_config();
        config.encoder_reward_grad = joint;
        let mut n = nets(&config);
        // a larger critic spread, so that the weights C_n − C̄ are not tiny
        let p: Vec<f32> = n.critic.params.iter().map(|w| 3.0 * w).collect();
        n.critic.params = p;
        n.sync(&cpu).unwrap();
        let z = n.encode_mean(&cpu, &traj.states, &traj.contexts).unwrap();
        let w = n.covariance_weights(&cpu, &traj, &z).unwrap();
        // the clamp in the widest gap between the middle half of the |r|: about half the
        // rows pass no gradient, none within a finite-difference step of the clamp
        let mut r: Vec<f32> = n.reward_of_latents(&cpu, &z).unwrap();
        r.iter_mut().for_each(|x| *x = x.abs());
        r.sort_by(f32::total_cmp);
        let q = r.len() / 4;
        let i = (q..3 * q)
            .max_by(|&a, &b| (r[a + 1] - r[a]).total_cmp(&(r[b + 1] - r[b])))
            .unwrap();
        assert!(r[i + 1] - r[i] > 4e-3, "{r:?}");
        let clamp = 0.5 * (r[i] + r[i + 1]);
        n.config.reward_clamp = clamp;
        let r = n.reward_of_latents(&cpu, &z).unwrap();
        let clamped = r.iter().filter(|x| x.abs() >= clamp).count();
        assert!(clamped > 0 && clamped < r.len(), "{clamped} of {}", r.len());
        // a covariance: per context, the trajectories' weights (C_n − C̄)/(NT) sum to zero,
        // and every state of a trajectory has its trajectory's weight
        let mut sums = [0.0f32; CONTEXTS];
        let mut at = 0;
        for (&len, &k) in traj.lens.iter().zip(&traj.context_of) {
            assert!(w[at..at + len].iter().all(|&x| x == w[at]));
            sums[k] += w[at];
            at += len;
        }
        assert!(sums.iter().all(|s| s.abs() < 1e-6), "{sums:?}");
        n.reward_loss_and_grads(&cpu, &traj, &z, &w).unwrap();
        let mut parts = vec![(Part::Reward, n.reward.grads.clone())];
        if joint {
            parts.push((Part::Hyper, n.encoder.input.ctx.grads.clone()));
            parts.push((Part::Trunk, n.encoder.trunk.grads.clone()));
        }
        for (part, grads) in parts {
            check_part(&cpu, &mut n, part, &grads, 40, 1e-3, &mut |n| {
                n.reward_loss_and_grads(&cpu, &traj, &z, &w).unwrap()
            });
        }
    }
}

/// Losses across backends (f32, different summation orders).
const TOL_LOSS: Tol = Tol {
    rel: 1e-4,
    abs: 1e-5,
};
/// Gradients and rewards across backends.
const TOL_GRAD: Tol = Tol {
    rel: 2e-3,
    abs: 1e-5,
};

/// The three losses, their gradients and the rewards on the CPU and the software adapter
/// (batches of 24 rows, penalty on 12, inference passes of 7: none a multiple of a tile).
#[test]
fn losses_gradients_and_rewards_match_between_backends() {
    let Some(gpu) = software_or_skip() else {
        return;
    };
    use contrairl_gpu::engine::Backend;
    let cpu = CpuBackend::new();
    let mut config = small_config();
    config.encoder_reward_grad = true;
    let mut desc = vec![0.0; CONTEXTS * CONTEXTS];
    for k in 0..CONTEXTS {
        desc[k * CONTEXTS + k] = 1.0;
    }
    let mut ng = Nets::new(&gpu, &config, OBS, &desc, CONTEXTS, PER, INFER, 10, 23).unwrap();
    let mut nc = nets(&config);
    let batch = random_batch(config.latent);
    let (lc, lg) = (
        nc.critic_loss_and_grads(&cpu, &batch).unwrap(),
        ng.critic_loss_and_grads(&gpu, &batch).unwrap(),
    );
    assert_close(
        "critic losses",
        &[lg.gap, lg.penalty],
        &[lc.gap as f64, lc.penalty as f64],
        TOL_LOSS,
    );
    let close = |what: &str, g: Vec<f32>, c: &[f32]| {
        assert_close(
            what,
            &g,
            &c.iter().map(|&x| x as f64).collect::<Vec<_>>(),
            TOL_GRAD,
        )
    };
    close(
        "critic grads",
        gpu.read(&ng.critic.grads).unwrap(),
        &nc.critic.grads,
    );
    let (vc, vg) = (
        nc.vae_loss_and_grads(&cpu, &batch).unwrap(),
        ng.vae_loss_and_grads(&gpu, &batch).unwrap(),
    );
    assert_close(
        "vae losses",
        &[vg.recon, vg.kl, vg.gap],
        &[vc.recon as f64, vc.kl as f64, vc.gap as f64],
        TOL_LOSS,
    );
    close(
        "hyper grads",
        gpu.read(&ng.encoder.input.ctx.grads).unwrap(),
        &nc.encoder.input.ctx.grads,
    );
    close(
        "trunk grads",
        gpu.read(&ng.encoder.trunk.grads).unwrap(),
        &nc.encoder.trunk.grads,
    );
    close(
        "decoder grads",
        gpu.read(&ng.decoders.grads).unwrap(),
        &nc.decoders.grads,
    );
    nc.critic_update(&cpu, &batch).unwrap();
    ng.critic_update(&gpu, &batch).unwrap();
    nc.vae_update(&cpu, &batch).unwrap();
    ng.vae_update(&gpu, &batch).unwrap();
    let traj = random_trajectories();
    let zc = nc.encode_mean(&cpu, &traj.states, &traj.contexts).unwrap();
    let zg = ng.encode_mean(&gpu, &traj.states, &traj.contexts).unwrap();
    close("latents", zg.clone(), &zc);
    let wc = nc.covariance_weights(&cpu, &traj, &zc).unwrap();
    let wg = ng.covariance_weights(&gpu, &traj, &zg).unwrap();
    close("covariance weights", wg.clone(), &wc);
    let (rc, rg) = (
        nc.reward_loss_and_grads(&cpu, &traj, &zc, &wc).unwrap(),
        ng.reward_loss_and_grads(&gpu, &traj, &zg, &wg).unwrap(),
    );
    assert_close("reward loss", &[rg], &[rc as f64], TOL_GRAD);
    close(
        "reward grads",
        gpu.read(&ng.reward.grads).unwrap(),
        &nc.reward.grads,
    );
    close(
        "encoder grads (reward)",
        gpu.read(&ng.encoder.trunk.grads).unwrap(),
        &nc.encoder.trunk.grads,
    );
    let rewards_c = nc
        .reward_of_states(&cpu, &traj.states, &traj.contexts)
        .unwrap();
    let rewards_g = ng
        .reward_of_states(&gpu, &traj.states, &traj.contexts)
        .unwrap();
    close("rewards", rewards_g, &rewards_c);
}

/// `conditioning = "none"`: one descriptor for every context, so the encoder maps a state to
/// the same z̄ whatever its context; the joint descriptor tells the contexts apart.
#[test]
fn unconditioned_encoder_ignores_the_context() {
    use contrairl_gpu::envs::{ContextTable, EnvKind};
    use contrairl_gpu::irl::methods::trairl::{descriptors, Conditioning};
    let cpu = CpuBackend::new();
    let table = ContextTable::builtin(EnvKind::Swimmer).unwrap();
    let m = table.contexts.len();
    let states = uniform(12, m * OBS, -1.0, 1.0);
    let one_state: Vec<f32> = states[..OBS].repeat(m);
    let contexts: Vec<u32> = (0..m as u32).collect();
    for (kind, same) in [(Conditioning::None, true), (Conditioning::Joint, false)] {
        let config = TrairlConfig {
            conditioning: kind,
            ..small_config()
        };
        let desc = descriptors(&table, kind);
        let mut n = Nets::new(&cpu, &config, OBS, &desc, m, 2, 5, 10, 1).unwrap();
        let z = n.encode_mean(&cpu, &one_state, &contexts).unwrap();
        let l = config.latent;
        let all_equal = (1..m).all(|k| z[k * l..(k + 1) * l] == z[..l]);
        assert_eq!(all_equal, same, "{kind:?}: {z:?}");
    }
}
