//! What this CPU can do at best, measured where the benchmark runs: the fp32 FMA throughput
//! bound (a loop of independent fused multiply-adds at the widest SIMD level the CPU has,
//! chosen at run time), the rate the linked GEMM library sustains on a large square GEMM, each
//! on one core and on every thread of the pool, the SIMD level and the CPU model. `bench`
//! states every case's GFLOP/s as a fraction of the sustained GEMM rate.

use std::time::Instant;

use super::cpu::gemm::{gemm, GemmLib};

/// The probe's figures.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Peak {
    pub cpu_model: String,
    /// The SIMD level the FMA loop ran at (and the widest the GEMM kernels can dispatch to).
    pub simd: &'static str,
    pub threads: usize,
    /// fp32 GFLOP/s of independent FMAs: one core, every thread at once.
    pub fma_one: f64,
    pub fma_all: f64,
    /// The GEMM library, its square size, its GFLOP/s on one core and on every thread.
    pub gemm_lib: &'static str,
    pub gemm_n: usize,
    pub gemm_one: f64,
    pub gemm_all: f64,
}

impl Peak {
    /// The rate every case is held to: the GEMM library's sustained rate on all threads.
    pub fn sustained(&self) -> f64 {
        self.gemm_all
    }

    pub fn to_lines(&self) -> String {
        format!(
            "cpu: {} ({} SIMD, {} threads)\n\
             fp32 FMA bound: {:.1} GFLOP/s on one core, {:.1} on {} threads\n\
             {} GEMM {n}×{n}×{n}: {:.1} GFLOP/s on one core, {:.1} on {} threads \
             (the sustained peak; %peak = a case's GFLOP/s over this)\n",
            self.cpu_model,
            self.simd,
            self.threads,
            self.fma_one,
            self.fma_all,
            self.threads,
            self.gemm_lib,
            self.gemm_one,
            self.gemm_all,
            self.threads,
            n = self.gemm_n,
        )
    }
}

/// The CPU's model name (`/proc/cpuinfo`), or `unknown CPU`.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

/// The widest fp32 FMA level this CPU runs: `avx512f`, `avx2+fma`, or `scalar`.
pub fn simd_level() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "avx512f";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return "avx2+fma";
        }
    }
    "scalar"
}

/// Independent accumulator chains of the FMA loop: enough to cover an FMA's latency on two
/// ports (4 cycles × 2).
const CHAINS: usize = 12;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn fma_loop_avx512(iters: usize) -> f32 {
    use std::arch::x86_64::*;
    let (a, b) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
    let mut acc = [_mm512_set1_ps(1.0); CHAINS];
    for _ in 0..iters {
        for r in acc.iter_mut() {
            *r = _mm512_fmadd_ps(*r, a, b);
        }
    }
    acc.iter().map(|&r| _mm512_reduce_add_ps(r)).sum()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn fma_loop_avx2(iters: usize) -> f32 {
    use std::arch::x86_64::*;
    let (a, b) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
    let mut acc = [_mm256_set1_ps(1.0); CHAINS];
    for _ in 0..iters {
        for r in acc.iter_mut() {
            *r = _mm256_fmadd_ps(*r, a, b);
        }
    }
    let mut lanes = [0.0f32; 8];
    let mut s = 0.0;
    for r in acc {
        // SAFETY: `lanes` holds 8 floats, the width of one 256-bit register.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), r) };
        s += lanes.iter().sum::<f32>();
    }
    s
}

/// Multiply-adds the compiler may vectorise at the build's baseline (no FMA assumed).
fn fma_loop_scalar(iters: usize) -> f32 {
    let mut acc = [[1.0f32; 8]; CHAINS];
    for _ in 0..iters {
        for r in acc.iter_mut() {
            for v in r.iter_mut() {
                *v = *v * 0.999_999 + 1e-7;
            }
        }
    }
    acc.iter().flatten().sum()
}

/// Lanes per FMA of `level`: 16 for AVX-512, 8 for AVX2 + FMA and for the scalar loop's 8
/// multiply-adds per chain.
fn lanes(level: &str) -> usize {
    match level {
        "avx512f" => 16,
        _ => 8,
    }
}

/// `iters` rounds of the FMA loop at `level` (its result, kept from the optimiser).
fn fma_loop(level: &str, iters: usize) -> f32 {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: `level` came from `simd_level`, which checked these features at run time.
        if level == "avx512f" {
            return unsafe { fma_loop_avx512(iters) };
        }
        if level == "avx2+fma" {
            return unsafe { fma_loop_avx2(iters) };
        }
    }
    let _ = level;
    fma_loop_scalar(iters)
}

/// Best of `repeats` timings of `f` in seconds.
fn best_secs(repeats: usize, mut f: impl FnMut()) -> f64 {
    (0..repeats)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// fp32 GFLOP/s of the FMA loop at `level`: on this thread alone, and on every thread of the
/// current pool at once. Each loop runs ≈ `secs` seconds.
pub fn fma_gflops(level: &'static str, secs: f64) -> (f64, f64) {
    let flops_per_iter = (CHAINS * lanes(level) * 2) as f64;
    // calibrate on one thread: iterations for ≈ `secs`
    let mut iters = 1 << 12;
    loop {
        let t = best_secs(1, || {
            std::hint::black_box(fma_loop(level, std::hint::black_box(iters)));
        });
        if t >= secs / 4.0 || iters >= 1 << 30 {
            iters = ((iters as f64) * secs / t.max(1e-9)).clamp(1.0, 1e10) as usize;
            break;
        }
        iters *= 4;
    }
    let work = flops_per_iter * iters as f64 / 1e9;
    // the loop is a pure function of its count: without the count through `black_box` in
    // every call, the optimiser computes it once, before the clock starts, and times nothing
    let one = work
        / best_secs(3, || {
            std::hint::black_box(fma_loop(level, std::hint::black_box(iters)));
        });
    let threads = rayon::current_num_threads();
    let all = work * threads as f64
        / best_secs(3, || {
            rayon::broadcast(|_| {
                std::hint::black_box(fma_loop(level, std::hint::black_box(iters)))
            });
        });
    (one, all)
}

/// GFLOP/s of `lib` on an `n × n × n` GEMM: single-threaded, and parallel over the pool.
pub fn gemm_gflops(lib: GemmLib, n: usize, repeats: usize) -> (f64, f64) {
    let a: Vec<f32> = (0..n * n).map(|i| (i % 7) as f32 * 0.1).collect();
    let b: Vec<f32> = (0..n * n).map(|i| (i % 5) as f32 * 0.1).collect();
    let mut c = vec![0.0f32; n * n];
    let work = 2.0 * (n * n * n) as f64 / 1e9;
    let mut run = |parallel: bool| {
        gemm(
            lib,
            &mut c,
            (n, n, n),
            false,
            &a,
            false,
            &b,
            false,
            parallel,
        );
        std::hint::black_box(c[0]);
    };
    run(true); // warm-up: page faults, thread start
    let one = work / best_secs(repeats, || run(false));
    let all = work / best_secs(repeats, || run(true));
    (one, all)
}

/// The whole probe for `lib` (GEMM 2048², or 1024² with `quick`).
pub fn probe(lib: GemmLib, quick: bool) -> Peak {
    let simd = simd_level();
    let (fma_one, fma_all) = fma_gflops(simd, if quick { 0.02 } else { 0.2 });
    let gemm_n = if quick { 1024 } else { 2048 };
    let (gemm_one, gemm_all) = gemm_gflops(lib, gemm_n, 3);
    Peak {
        cpu_model: cpu_model(),
        simd,
        threads: rayon::current_num_threads(),
        fma_one,
        fma_all,
        gemm_lib: lib.name(),
        gemm_n,
        gemm_one,
        gemm_all,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_fma_level_the_cpu_has_computes_the_same_chain() {
        // a(1) chain: x ← 0.999999 x + 1e-7 from 1, the same in every lane and chain
        let want = {
            let mut x = 1.0f32;
            for _ in 0..100 {
                x = x * 0.999_999 + 1e-7;
            }
            x
        };
        let level = simd_level();
        for l in ["scalar", level] {
            let got = fma_loop(l, 100) / (CHAINS * lanes(l)) as f32;
            assert!((got - want).abs() < 1e-5, "{l}: {got} vs {want}");
        }
    }

    #[test]
    fn the_probe_gives_rates_a_cpu_can_reach() {
        let p = probe(GemmLib::Faer, true);
        // one core does at most 2 FMA ports × 16 lanes × 2 flops per cycle: ≤ 384 GFLOP/s
        // at 6 GHz; a rate above that timed nothing (the loop hoisted out of the clock)
        let per_core_bound = 400.0;
        let threads = rayon::current_num_threads() as f64;
        for (what, v, cores) in [
            ("fma one", p.fma_one, 1.0),
            ("fma all", p.fma_all, threads),
            ("gemm one", p.gemm_one, 1.0),
            ("gemm all", p.gemm_all, threads),
        ] {
            assert!(v.is_finite() && v > 0.1, "{what}: {v}");
            assert!(
                v < per_core_bound * cores,
                "{what}: {v} GFLOP/s on {cores} cores"
            );
        }
        assert!(!p.cpu_model.is_empty());
        assert!(p.to_lines().contains("GEMM 1024×1024×1024"));
    }
}
