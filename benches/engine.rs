//! Criterion benches of the CPU backend's hot kernels at the paper's sizes: the pairwise margin
//! loss (N = 4800, d = 4 and 2, with its normalisation), the expert × learner cross margin at the
//! quick preset's 1024 × 1024 (vectorised kernel beside the scalar loop it replaced), the
//! dynamics encoder at 4800, and
//! SAC-sized MLPs (in → 256 → 256 → out, batch 1024) for M = 1 and 12. The `bench` subcommand
//! times the same cases on every backend side by side.

use criterion::{criterion_group, criterion_main, Criterion};

use contrairl_gpu::engine::nn::{Encoder, EncoderSpec, InContext, Mlp, MlpSpec};
use contrairl_gpu::engine::testing::{ints, scalar_cross, uniform, unit_rows};
use contrairl_gpu::engine::{Act, Backend, CpuBackend, CrossSpec, PairwiseSpec};

fn pairwise(c: &mut Criterion) {
    let b = CpuBackend::new();
    let n = 4800;
    let factor = ints(1, n, 4);
    let phase = uniform(2, n, 0.0, 1.0);
    for d in [4usize, 2] {
        let spec = PairwiseSpec::paper(n, d);
        let z = unit_rows(d as u64, n, d);
        let (mut u, mut norms, mut du, mut dz) = (
            vec![0.0; n * d],
            vec![0.0; n],
            vec![0.0; n * d],
            vec![0.0; n * d],
        );
        let mut loss = vec![0.0; 1];
        c.bench_function(&format!("pairwise fwd+bwd N=4800 d={d}"), |bench| {
            bench.iter(|| {
                b.l2_normalize(n, d, &z, &mut u, &mut norms).unwrap();
                b.pairwise_margin(&spec, &u, &factor, &phase, &mut du, &mut loss, 0)
                    .unwrap();
                b.l2_normalize_backward(n, d, &u, &norms, &du, &mut dz)
                    .unwrap();
            })
        });
    }
}

/// The expert–learner margin term of L_E (one space, one encoder update of the quick preset):
/// the backend's kernel and the scalar loop on the same unit vectors, side by side. The margin
/// is 0.5 (the paper's) unless `CROSS_MARGIN` says otherwise (2.0: no pair above it; −2.0: all).
fn cross(c: &mut Criterion) {
    let b = CpuBackend::new();
    let n = 1024;
    for d in [4usize, 2] {
        let spec = CrossSpec {
            na: n,
            nb: n,
            dim: d,
            margin: std::env::var("CROSS_MARGIN").map_or(0.5, |m| {
                m.parse().expect("CROSS_MARGIN must be a number, e.g. 0.5")
            }),
        };
        let (ua, ub) = (unit_rows(5, n, d), unit_rows(6, n, d));
        let (mut da, mut db, mut loss) = (vec![0.0; n * d], vec![0.0; n * d], vec![0.0; 1]);
        c.bench_function(&format!("cross margin 1024x1024 d={d}"), |bench| {
            bench.iter(|| {
                b.cross_margin(&spec, &ua, &ub, &mut da, &mut db, &mut loss, 0)
                    .unwrap()
            })
        });
        c.bench_function(
            &format!("cross margin 1024x1024 d={d} scalar loop"),
            |bench| bench.iter(|| scalar_cross(&spec, &ua, &ub)),
        );
    }
}

fn encoder(c: &mut Criterion) {
    let b = CpuBackend::new();
    let n = 4800;
    let desc: Vec<f32> = (0..16).map(|i| (i % 5 == 0) as u8 as f32).collect();
    let s = uniform(3, n * 17, -1.0, 1.0);
    let ids = ints(4, n, 4);
    for (name, spec) in [
        ("dynamics", EncoderSpec::paper_dynamics(17, 4)),
        ("goal", EncoderSpec::paper_goal(17, 4)),
    ] {
        let dz = uniform(5, n * spec.latent, -1.0, 1.0);
        let mut enc = Encoder::new(&b, spec, n, 1).unwrap();
        c.bench_function(&format!("{name} encoder fwd+bwd N=4800"), |bench| {
            bench.iter(|| {
                enc.forward(&b, InContext::new(&desc, &s, &ids)).unwrap();
                enc.backward(&b, InContext::new(&desc, &s, &ids), &dz)
                    .unwrap();
            })
        });
    }
}

fn mlp(c: &mut Criterion) {
    let b = CpuBackend::new();
    let batch = 1024;
    for (name, sizes) in [
        ("critic", vec![23, 256, 256, 1]),
        ("actor", vec![17, 256, 256, 12]),
    ] {
        for m in [1usize, 12] {
            let (inp, out) = (sizes[0], sizes[3]);
            let spec = MlpSpec {
                models: m,
                sizes: sizes.clone(),
                hidden: Act::Relu,
                output: Act::Identity,
            };
            let x = uniform(6, m * batch * inp, -1.0, 1.0);
            let dout = uniform(7, m * batch * out, -1.0, 1.0);
            let mut net = Mlp::new(&b, spec, batch, 1).unwrap();
            c.bench_function(&format!("SAC {name} MLP fwd+bwd M={m} B=1024"), |bench| {
                bench.iter(|| {
                    net.forward(&b, &x).unwrap();
                    net.backward(&b, &x, &dout, None).unwrap();
                })
            });
        }
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = pairwise, cross, encoder, mlp
}
criterion_main!(benches);
