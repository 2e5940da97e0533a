//! Criterion bench of one batched SAC update on the CPU backend at the paper's sizes
//! (batch 1024, [256, 256]) and the quick preset's (batch 256, [64, 64]), HalfCheetah (obs 17,
//! act 6), for M = 1 and M = 12 agents.
//! Updates per second per context = M / (time per batched update). Issue target: ≥ 61
//! updates/s per context (2× SB3's 30.5 on this machine). Runs once per GEMM library the
//! build links (`--features openblas` adds OpenBLAS beside faer), side by side.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};

use contrairl_gpu::algo::sac::{Sac, SacConfig};
use contrairl_gpu::engine::testing::uniform;
use contrairl_gpu::engine::{CpuBackend, GemmLib};

fn update(c: &mut Criterion) {
    let (o, a) = (17, 6);
    let paper = SacConfig::default();
    let quick = SacConfig {
        hidden: vec![64, 64],
        batch_size: 256,
        ..SacConfig::default()
    };
    let mut group = c.benchmark_group("sac update");
    group.sample_size(10);
    for (&lib, m, config) in GemmLib::available().iter().flat_map(|l| {
        [(l, 1usize), (l, 12)]
            .into_iter()
            .flat_map(|(l, m)| [(l, m, paper.clone()), (l, m, quick.clone())])
    }) {
        let bs = config.batch_size;
        let h = config.hidden[0];
        let b = CpuBackend::with_gemm(lib);
        let seeds: Vec<u64> = (0..m as u64).collect();
        let mut sac = Sac::new(&b, config, o, a, &seeds).unwrap();
        let obs = uniform(1, m * bs * o, -2.0, 2.0);
        let act = uniform(2, m * bs * a, -1.0, 1.0);
        let next = uniform(3, m * bs * o, -2.0, 2.0);
        let r = uniform(4, m * bs, -1.0, 1.0);
        let done = vec![false; m * bs];
        // throughput in elements = agent updates (criterion reports elements/s)
        group.throughput(Throughput::Elements(m as u64));
        let name = format!("{} B={bs} [{h},{h}] obs=17 act=6 M={m}", lib.name());
        group.bench_function(name, |bench| {
            bench.iter(|| sac.update(&b, &obs, &act, &next, &r, &done).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, update);
criterion_main!(benches);
