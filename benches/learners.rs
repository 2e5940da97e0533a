//! Criterion bench of the two learners side by side at each preset's sizes, HalfCheetah
//! (obs 17, act 6) with its M = 12 contexts: the batched SAC update that ConTraIRL, C-AIRL and
//! TraIRL train (`policy.hidden`, `policy.batch_size` of the preset) and SFM's TD3-style
//! successor-feature update (its own `sfm.sf_hidden`, `sfm.actor_hidden`, d = `sfm.features`,
//! on the preset's batch, its target-smoothing draws included; φ(s) of the batch, ≈ 1.5% of
//! its arithmetic, is not). One iteration is two updates of each: SFM's actor steps every
//! second update (`sfm.policy_delay` = 2), so two updates are one whole cycle. At the quick
//! preset the update is ≈ 99% of an SFM epoch and ≈ 65% of a ConTraIRL one (README "Epoch
//! cost of every method"): where ConTraIRL's other phases (encoder, relabel) outweigh SFM's
//! (features, φ), SFM/SAC here is an upper bound of SFM/ConTraIRL per epoch. The aim
//! is ≤ 1.5× per epoch on the same preset.
//!
//! `cargo bench --bench learners` (`RAYON_NUM_THREADS=1` for one thread).

use criterion::{criterion_group, criterion_main, Criterion};

use contrairl_gpu::algo::sac::Sac;
use contrairl_gpu::engine::testing::uniform;
use contrairl_gpu::engine::CpuBackend;
use contrairl_gpu::irl::config::TrainConfig;
use contrairl_gpu::irl::methods::sfm::learner::{SfBatch, SfLearner};

const OBS: usize = 17;
const ACT: usize = 6;
const M: usize = 12;

fn learners(c: &mut Criterion) {
    let b = CpuBackend::new();
    let seeds: Vec<u64> = (0..M as u64).collect();
    let mut group = c.benchmark_group("learner, 2 updates");
    group.sample_size(10);
    for preset in ["quick", "paper"] {
        let config = TrainConfig::preset(preset).unwrap();
        let sac_config = config.sac();
        let bs = sac_config.batch_size;
        let rows = M * bs;
        let obs = uniform(1, rows * OBS, -2.0, 2.0);
        let act = uniform(2, rows * ACT, -1.0, 1.0);
        let next = uniform(3, rows * OBS, -2.0, 2.0);
        let r = uniform(4, rows, -1.0, 1.0);
        let done = vec![false; rows];

        let mut sac = Sac::new(&b, sac_config.clone(), OBS, ACT, &seeds).unwrap();
        let name = format!("{preset}: SAC {:?} B={bs} M={M}", sac_config.hidden);
        group.bench_function(name, |bench| {
            bench.iter(|| {
                for _ in 0..2 {
                    sac.update(&b, &obs, &act, &next, &r, &done).unwrap();
                }
            })
        });

        let sfm = config.sfm.clone().unwrap_or_default();
        let d = sfm.features;
        let mut learner = SfLearner::new(&b, &sfm, OBS, ACT, bs, 1, &seeds).unwrap();
        let mut batch = SfBatch {
            obs: obs.clone(),
            next_obs: next.clone(),
            actions: act.clone(),
            phi: uniform(5, rows * d, -1.0, 1.0),
            terminated: done.clone(),
            noise: Vec::new(),
        };
        let expert: Vec<f64> = uniform(6, M * d, -1.0, 1.0)
            .into_iter()
            .map(f64::from)
            .collect();
        let name = format!("{preset}: SFM {:?} d={d} B={bs} M={M}", sfm.sf_hidden);
        group.bench_function(name, |bench| {
            bench.iter(|| {
                for _ in 0..2 {
                    // the target-smoothing draws of every update, as `Sfm::update` makes them
                    batch.noise = learner.draw_noise();
                    learner.update(&b, &batch, &expert).unwrap();
                }
            })
        });
    }
    group.finish();
}

criterion_group!(benches, learners);
criterion_main!(benches);
