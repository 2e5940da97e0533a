//! Test support: named tolerances, closeness checks, seeded data and naive f64 references
//! of every kernel (the ground truth both backends are compared against).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::shapes::{Act, CrossSpec, GatherDims, LinearDims, PairwiseSpec, ParamAt};

/// Set to skip every test that needs the software adapter (a machine without Vulkan).
pub const SKIP_GPU_TESTS: &str = "CONTRAIRL_SKIP_GPU_TESTS";

/// Prints `SKIP: <test>: <why>` straight to the process's stderr — past the test harness's
/// output capture, so a skipped test never reads as a silent pass.
pub fn skip(why: &str) {
    use std::io::Write;
    let thread = std::thread::current();
    let test = thread.name().unwrap_or("test");
    let _ = writeln!(std::io::stderr().lock(), "SKIP: {test}: {why}");
}

/// The software adapter (Mesa lavapipe) for a cross-backend test; `None`, after [`skip`], when
/// [`SKIP_GPU_TESTS`] is set. Panics with the install hint when no adapter exists.
pub fn software_or_skip() -> Option<super::GpuBackend> {
    if std::env::var_os(SKIP_GPU_TESTS).is_some() {
        skip(&format!(
            "{SKIP_GPU_TESTS} is set (software-adapter test not run)"
        ));
        return None;
    }
    Some(super::devices::software().expect(
        "no software adapter (install mesa-vulkan-drivers) — or set CONTRAIRL_SKIP_GPU_TESTS=1",
    ))
}

/// A relative + absolute tolerance: `|a − b| <= abs + rel·|b|`.
#[derive(Clone, Copy, Debug)]
pub struct Tol {
    pub rel: f64,
    pub abs: f64,
}

/// GEMM-based kernels in f32 vs an f64 reference.
pub const TOL_GEMM: Tol = Tol {
    rel: 1e-4,
    abs: 1e-5,
};
/// Elementwise kernels (transcendentals may differ by a few ulps across platforms).
pub const TOL_ELEM: Tol = Tol {
    rel: 1e-5,
    abs: 1e-6,
};
/// Reductions over many terms (mean losses), f32 accumulation order differs per backend.
pub const TOL_REDUCE: Tol = Tol {
    rel: 1e-4,
    abs: 1e-6,
};
/// Normal draws: same integer bits, `ln/sqrt/cos` within a few ulps.
pub const TOL_RNG: Tol = Tol {
    rel: 1e-5,
    abs: 1e-6,
};
/// Central finite differences in f32 (see each test for its step).
pub const TOL_FD: Tol = Tol {
    rel: 2e-2,
    abs: 2e-3,
};

/// Panics with the worst offending index if `got` and `want` differ beyond `tol`.
pub fn assert_close(what: &str, got: &[f32], want: &[f64], tol: Tol) {
    assert_eq!(
        got.len(),
        want.len(),
        "{what}: length {} vs expected {}",
        got.len(),
        want.len()
    );
    let mut worst: Option<(usize, f64)> = None;
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let err = (g as f64 - w).abs();
        let bound = tol.abs + tol.rel * w.abs();
        // NaN counts as a failure
        if err.is_nan() || err > bound {
            let excess = err / bound;
            if worst.is_none_or(|(_, e)| excess > e) {
                worst = Some((i, excess));
            }
        }
    }
    if let Some((i, excess)) = worst {
        panic!(
            "{what}: element {i} is {} but expected {} ({excess:.1}× the tolerance {tol:?})",
            got[i], want[i]
        );
    }
}

/// Like [`assert_close`] for f32 expectations.
pub fn assert_close32(what: &str, got: &[f32], want: &[f32], tol: Tol) {
    let w: Vec<f64> = want.iter().map(|&v| v as f64).collect();
    assert_close(what, got, &w, tol);
}

/// Seeded uniform data in `[lo, hi)`.
pub fn uniform(seed: u64, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.gen_range(lo..hi)).collect()
}

/// Seeded integers in `0..k`.
pub fn ints(seed: u64, n: usize, k: u32) -> Vec<u32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.gen_range(0..k)).collect()
}

pub fn to64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn act64(act: Act, z: f64) -> f64 {
    match act {
        Act::Identity => z,
        Act::Relu => z.max(0.0),
        Act::Tanh => z.tanh(),
    }
}

fn dact64(act: Act, y: f64) -> f64 {
    match act {
        Act::Identity => 1.0,
        Act::Relu => (y > 0.0) as u8 as f64,
        Act::Tanh => 1.0 - y * y,
    }
}

/// Naive `y = act(x W^T + b)` per model.
pub fn ref_linear_forward(d: LinearDims, act: Act, x: &[f32], p: &[f32], at: ParamAt) -> Vec<f64> {
    let (nb, ni, no) = (d.batch, d.inp, d.out);
    let mut y = vec![0.0; d.y_len()];
    for m in 0..d.models {
        for b in 0..nb {
            for o in 0..no {
                let mut s = p[at.b + m * no + o] as f64;
                for k in 0..ni {
                    s += x[(m * nb + b) * ni + k] as f64 * p[at.w + (m * no + o) * ni + k] as f64;
                }
                y[(m * nb + b) * no + o] = act64(act, s);
            }
        }
    }
    y
}

/// Naive backward: returns `(dw (M,out,in), db (M,out), dx (M,B,in))` from dL/dy and `y`.
pub fn ref_linear_backward(
    d: LinearDims,
    act: Act,
    x: &[f32],
    p: &[f32],
    at: ParamAt,
    y: &[f64],
    dy: &[f32],
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (nb, ni, no) = (d.batch, d.inp, d.out);
    let (mut dw, mut db, mut dx) = (
        vec![0.0; d.w_len()],
        vec![0.0; d.b_len()],
        vec![0.0; d.x_len()],
    );
    for m in 0..d.models {
        for b in 0..nb {
            for o in 0..no {
                let r = (m * nb + b) * no + o;
                let dz = dy[r] as f64 * dact64(act, y[r]);
                db[m * no + o] += dz;
                for k in 0..ni {
                    dw[(m * no + o) * ni + k] += dz * x[(m * nb + b) * ni + k] as f64;
                    dx[(m * nb + b) * ni + k] += dz * p[at.w + (m * no + o) * ni + k] as f64;
                }
            }
        }
    }
    (dw, db, dx)
}

/// Naive gathered layer forward.
pub fn ref_gather_forward(d: GatherDims, act: Act, x: &[f32], g: &[u32], t: &[f32]) -> Vec<f64> {
    let (ni, no, row) = (d.inp, d.out, d.row_len());
    let mut y = vec![0.0; d.batch * no];
    for n in 0..d.batch {
        let tr = &t[g[n] as usize * row..];
        for o in 0..no {
            let mut s = tr[no * ni + o] as f64;
            for k in 0..ni {
                s += tr[o * ni + k] as f64 * x[n * ni + k] as f64;
            }
            y[n * no + o] = act64(act, s);
        }
    }
    y
}

/// Naive gathered layer backward: `(dtable, dx)`.
#[allow(clippy::too_many_arguments)]
pub fn ref_gather_backward(
    d: GatherDims,
    act: Act,
    x: &[f32],
    g: &[u32],
    t: &[f32],
    y: &[f64],
    dy: &[f32],
) -> (Vec<f64>, Vec<f64>) {
    let (ni, no, row) = (d.inp, d.out, d.row_len());
    let mut dt = vec![0.0; d.groups * row];
    let mut dx = vec![0.0; d.batch * ni];
    for n in 0..d.batch {
        let base = g[n] as usize * row;
        for o in 0..no {
            let dz = dy[n * no + o] as f64 * dact64(act, y[n * no + o]);
            dt[base + no * ni + o] += dz;
            for k in 0..ni {
                dt[base + o * ni + k] += dz * x[n * ni + k] as f64;
                dx[n * ni + k] += dz * t[base + o * ni + k] as f64;
            }
        }
    }
    (dt, dx)
}

/// Naive O(N²) pairwise margin loss on unit vectors: `(mean loss, dL/du)`.
pub fn ref_pairwise(
    spec: &PairwiseSpec,
    u: &[f32],
    factor: &[u32],
    phase: &[f32],
) -> (f64, Vec<f64>) {
    let (n, d) = (spec.n, spec.dim);
    let p = spec.pairs() as f64;
    let mut loss = 0.0;
    let mut du = vec![0.0; n * d];
    for i in 0..n {
        for j in i + 1..n {
            let sim: f64 = (0..d)
                .map(|k| u[i * d + k] as f64 * u[j * d + k] as f64)
                .sum();
            let same = factor[i] == factor[j];
            let dp = (phase[i] as f64 - phase[j] as f64).abs();
            let delta = spec.delta as f64;
            let (l, g) = if same && dp < delta {
                (1.0 - sim, -1.0)
            } else {
                let eps = if same {
                    let t = ((dp - delta) / (1.0 - delta)).clamp(0.0, 1.0);
                    spec.margin_hi as f64 - (spec.margin_hi as f64 - spec.margin_lo as f64) * t
                } else {
                    spec.diff_margin as f64
                };
                if sim > eps {
                    (sim - eps, 1.0)
                } else {
                    (0.0, 0.0)
                }
            };
            loss += l;
            for k in 0..d {
                du[i * d + k] += g * u[j * d + k] as f64 / p;
                du[j * d + k] += g * u[i * d + k] as f64 / p;
            }
        }
    }
    (loss / p, du)
}

/// Naive cross form: `(mean loss, dua, dub)`.
pub fn ref_cross(spec: &CrossSpec, ua: &[f32], ub: &[f32]) -> (f64, Vec<f64>, Vec<f64>) {
    let d = spec.dim;
    let p = spec.pairs() as f64;
    let (mut loss, mut da, mut db) = (0.0, vec![0.0; spec.na * d], vec![0.0; spec.nb * d]);
    for i in 0..spec.na {
        for j in 0..spec.nb {
            let sim: f64 = (0..d)
                .map(|k| ua[i * d + k] as f64 * ub[j * d + k] as f64)
                .sum();
            if sim > spec.margin as f64 {
                loss += sim - spec.margin as f64;
                for k in 0..d {
                    da[i * d + k] += ub[j * d + k] as f64 / p;
                    db[j * d + k] += ua[i * d + k] as f64 / p;
                }
            }
        }
    }
    (loss / p, da, db)
}

/// The CPU backend's cross form as it was written before it was vectorised: one
/// row at a time, every pair's similarity summed over `k` in order, the pairs above the margin
/// added to f64 sums in index order. The vectorised kernel must return the same bits.
pub fn scalar_cross(spec: &CrossSpec, ua: &[f32], ub: &[f32]) -> (f32, Vec<f32>, Vec<f32>) {
    let d = spec.dim;
    let inv_p = 1.0 / spec.pairs() as f64;
    let side = |rows: &[f32], others: &[f32]| -> (f64, Vec<f32>) {
        let mut out = vec![0.0f32; rows.len()];
        let mut total = 0.0f64;
        for (o, r) in out.chunks_exact_mut(d).zip(rows.chunks_exact(d)) {
            let mut loss = 0.0f64;
            let mut acc = [0.0f64; 8];
            for other in others.chunks_exact(d) {
                let sim: f32 = r.iter().zip(other).map(|(a, b)| a * b).sum();
                if sim > spec.margin {
                    loss += (sim - spec.margin) as f64;
                    for k in 0..d {
                        acc[k] += other[k] as f64;
                    }
                }
            }
            for k in 0..d {
                o[k] = (acc[k] * inv_p) as f32;
            }
            total += loss;
        }
        (total, out)
    };
    let (loss, da) = side(ua, ub);
    let (_, db) = side(ub, ua);
    ((loss * inv_p) as f32, da, db)
}

/// Naive reparameterised Gaussian: `(z (rows, dim), kl (rows,))` with the log-variance
/// clamped at ±[`LOG_VAR_CLAMP`](super::shapes::LOG_VAR_CLAMP).
pub fn ref_vae_sample_kl(
    dim: usize,
    mu: &[f32],
    log_var: &[f32],
    eps: &[f32],
) -> (Vec<f64>, Vec<f64>) {
    let c = super::shapes::LOG_VAR_CLAMP as f64;
    let mut z = vec![0.0; mu.len()];
    let mut kl = vec![0.0; mu.len() / dim];
    for j in 0..mu.len() {
        let (m, lv) = (mu[j] as f64, (log_var[j] as f64).clamp(-c, c));
        z[j] = m + (0.5 * lv).exp() * eps[j] as f64;
        kl[j / dim] += 0.5 * (m * m + lv.exp() - lv - 1.0);
    }
    (z, kl)
}

/// Naive backward of [`ref_vae_sample_kl`] for `Σ dz ⊙ z + w_kl Σ kl`: `(dμ, dlog σ²)`.
pub fn ref_vae_sample_kl_backward(
    w_kl: f32,
    mu: &[f32],
    log_var: &[f32],
    eps: &[f32],
    dz: &[f32],
) -> (Vec<f64>, Vec<f64>) {
    let (c, w) = (super::shapes::LOG_VAR_CLAMP as f64, w_kl as f64);
    let dmu = (0..mu.len())
        .map(|j| dz[j] as f64 + w * mu[j] as f64)
        .collect();
    let dlv = (0..mu.len())
        .map(|j| {
            let lv = log_var[j] as f64;
            if lv.abs() < c {
                dz[j] as f64 * 0.5 * (0.5 * lv).exp() * eps[j] as f64 + w * 0.5 * (lv.exp() - 1.0)
            } else {
                0.0
            }
        })
        .collect();
    (dmu, dlv)
}

/// Naive WGAN-GP outer piece: `(P = mean_i (‖g_i‖ − 1)², weight · ∂P/∂g)` of `g: (rows, dim)`.
pub fn ref_penalty_outer(dim: usize, weight: f32, g: &[f32]) -> (f64, Vec<f64>) {
    let rows = g.len() / dim;
    let mut p = 0.0;
    let mut gbar = vec![0.0; g.len()];
    for (i, row) in g.chunks_exact(dim).enumerate() {
        let norm = row.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
        p += (norm - 1.0).powi(2) / rows as f64;
        if norm > 0.0 {
            for (k, &x) in row.iter().enumerate() {
                gbar[i * dim + k] =
                    weight as f64 * 2.0 * (norm - 1.0) * x as f64 / (norm * rows as f64);
            }
        }
    }
    (p, gbar)
}

/// Unit rows of random data `(n, d)`, each row normalised in f64.
pub fn unit_rows(seed: u64, n: usize, d: usize) -> Vec<f32> {
    let mut z = uniform(seed, n * d, -1.0, 1.0);
    for r in z.chunks_exact_mut(d) {
        let norm = r
            .iter()
            .map(|&v| (v as f64).powi(2))
            .sum::<f64>()
            .sqrt()
            .max(1e-6);
        for v in r.iter_mut() {
            *v = (*v as f64 / norm) as f32;
        }
    }
    z
}

/// Busy threads that compete for the cores while a determinism test runs (stopped and
/// joined on drop): a run whose result depended on thread scheduling would differ between
/// two runs made under this load.
pub struct CpuHog {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl CpuHog {
    /// Starts `n` spinning threads.
    pub fn start(n: usize) -> CpuHog {
        use std::sync::atomic::{AtomicBool, Ordering};
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let threads = (0..n)
            .map(|k| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 1.0f64 + k as f64;
                    while !stop.load(Ordering::Relaxed) {
                        for _ in 0..10_000 {
                            x = (x * 1.000_001).sin() + 1.5;
                        }
                        std::hint::black_box(x);
                    }
                })
            })
            .collect();
        CpuHog { stop, threads }
    }
}

impl Drop for CpuHog {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}
