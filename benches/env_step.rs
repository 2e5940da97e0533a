//! Env step throughput beside a bare `mj_step` loop on the same model (the ratio is our
//! overhead), and 12 Ant contexts stepped on 1 vs 2 threads.

use contrairl_gpu::envs::{ContextTable, Env, EnvKind, VecEnv};
use contrairl_gpu::mujoco::Data;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::time::Duration;

/// A fixed pseudo-random action sequence in [-1, 1] (same for both loops).
fn actions(n_steps: usize, dim: usize) -> Vec<f32> {
    let mut x = 0x2545_f491_4f6c_dd1du64;
    (0..n_steps * dim)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        })
        .collect()
}

const SEQ: usize = 1000;

fn env_vs_bare(c: &mut Criterion) {
    let mut group = c.benchmark_group("env_step");
    group.throughput(Throughput::Elements(1));
    for kind in [
        EnvKind::HalfCheetah,
        EnvKind::Swimmer,
        EnvKind::Walker2d,
        EnvKind::Ant,
    ] {
        let a = actions(SEQ, kind.action_dim());
        let dim = kind.action_dim();
        // Where the env's episodes end on this action sequence, so the bare loop resets there too
        // (a fallen Walker2d or a flipped Ant costs differently from a live one).
        let mut env = Env::gymnasium(kind, 0).unwrap();
        let ends: Vec<bool> = (0..SEQ)
            .map(|t| {
                let out = env.step(&a[t * dim..(t + 1) * dim]).unwrap();
                let end = out.terminated || out.truncated;
                if end {
                    env.reset().unwrap();
                }
                end
            })
            .collect();
        let mut env = Env::gymnasium(kind, 0).unwrap();
        let mut t = 0usize;
        group.bench_function(format!("{kind}/env"), |b| {
            b.iter(|| {
                let out = env.step(&a[(t % SEQ) * dim..(t % SEQ + 1) * dim]).unwrap();
                t += 1;
                if out.terminated || out.truncated {
                    env.reset().unwrap();
                }
                out.reward
            })
        });
        // The bare loop: the same model, frame_skip mj_step calls per env step, nothing else;
        // and the same plus the mj_rnePostConstraint that Gymnasium v5 runs after every step.
        for with_rne in [false, true] {
            let model = Env::load_model(kind).unwrap();
            let mut data = Data::new(model);
            let fs = kind.frame_skip();
            let mut t = 0usize;
            let name = if with_rne {
                "bare_mj_step+rne"
            } else {
                "bare_mj_step"
            };
            group.bench_function(format!("{kind}/{name}"), |b| {
                b.iter(|| {
                    let i = t % SEQ;
                    for (c, x) in data.ctrl_mut().iter_mut().zip(&a[i * dim..(i + 1) * dim]) {
                        *c = f64::from(*x);
                    }
                    data.step_unchecked(fs);
                    if with_rne {
                        data.rne_post_constraint();
                    }
                    t += 1;
                    if ends[i] {
                        data.reset();
                    }
                    data.qpos()[0]
                })
            });
        }
    }
    group.finish();
}

fn vec_env_threads(c: &mut Criterion) {
    let table = ContextTable::builtin(EnvKind::Ant).unwrap();
    let model = Env::load_model(EnvKind::Ant).unwrap();
    let n = 12;
    let a = actions(SEQ, n * 8);
    let mut group = c.benchmark_group("vec_env_ant12");
    group.throughput(Throughput::Elements(n as u64));
    for threads in [1usize, 2] {
        let envs = table.contexts[..n]
            .iter()
            .enumerate()
            .map(|(i, ctx)| Env::for_context(&table, ctx, model.clone(), i as u64).unwrap())
            .collect();
        let mut v = VecEnv::new(envs, threads).unwrap();
        let mut t = 0usize;
        group.bench_function(format!("threads={threads}"), |b| {
            b.iter(|| {
                let s = v
                    .step(&a[(t % SEQ) * n * 8..(t % SEQ + 1) * n * 8])
                    .unwrap();
                t += 1;
                s.outcomes.len()
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(Duration::from_secs(4)).warm_up_time(Duration::from_secs(1)).sample_size(30);
    targets = env_vs_bare, vec_env_threads
}
criterion_main!(benches);
