//! CPU tanh-squashed Gaussian policy head (SB3 `SquashedDiagGaussianDistribution`) and its
//! reparameterised backward.
//!
//! Each task of rows gathers the head's means and log-stds into contiguous element arrays,
//! runs one branch-free pass over the elements (the normal draw, `exp`, `tanh`, `sech²`, `ln`:
//! [`crate::engine::vmath`]), compiled for AVX2 as well and picked at run time, then sums each
//! row's log-probability terms in order. Plain multiplies and adds, no fused multiply-add: the
//! same bits on every SIMD path and at every thread count.

use rayon::prelude::*;

use crate::engine::rng::normal;
use crate::engine::shapes::{PolicyDims, PolicyDraw, LOG_STD_MAX, LOG_STD_MIN, TANH_EPS};
use crate::engine::vmath;

/// |u| beyond which [`sech2`] is taken as 0 (same constant in the WGSL kernels).
pub const SECH2_ZERO_BEYOND: f32 = 20.0;

/// `ln(2π) / 2`.
pub const HALF_LN_2PI: f32 = 0.918_938_5;

/// `1 − tanh(u)² = sech²(u) = 4t/(1+t)²` with `t = e^{−2|u|}`: the well-conditioned form of
/// SB3's `1 − a²` (which loses all digits as `a → ±1` and then differs across platforms).
/// Past |u| = [`SECH2_ZERO_BEYOND`] it is 0: sech²(20) ≈ 1.7e−17 no longer changes
/// `sech² + 1e−6` in f32, and saturated policies would otherwise compute with denormals
/// (`t` would underflow for |u| > 43), which is very slow on x86.
#[inline(always)]
pub fn sech2(u: f32) -> f32 {
    let t = vmath::exp(-2.0 * u.abs());
    let s = 4.0 * t / ((1.0 + t) * (1.0 + t));
    // a select, not an early return, so that a loop over elements vectorises
    if u.abs() > SECH2_ZERO_BEYOND {
        0.0
    } else {
        s
    }
}

/// Rows of the policy head per parallel task: each row is independent of the others, so the
/// split changes no bits, and ≥ 64 rows keep a task well above rayon's hand-off cost.
const ROWS_PER_TASK: usize = 64;

/// Whether this CPU runs the AVX2 build of the element passes.
fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// One task's rows `r0 ..` as contiguous `(rows·A,)` element arrays: the means, the clamped
/// log-stds and, for a draw, each element's noise stream (seed and index).
struct Elements {
    mean: Vec<f32>,
    log_std: Vec<f32>,
    seed: Vec<u32>,
    index: Vec<u32>,
}

impl Elements {
    fn gather(d: PolicyDims, head: &[f32], r0: usize, rows: usize, seeds: Option<&[u32]>) -> Self {
        let a = d.act_dim;
        let n = rows * a;
        let mut e = Elements {
            mean: Vec::with_capacity(n),
            log_std: Vec::with_capacity(n),
            seed: Vec::with_capacity(if seeds.is_some() { n } else { 0 }),
            index: Vec::with_capacity(if seeds.is_some() { n } else { 0 }),
        };
        for r in r0..r0 + rows {
            let h = &head[r * 2 * a..(r + 1) * 2 * a];
            e.mean.extend_from_slice(&h[..a]);
            e.log_std
                .extend(h[a..].iter().map(|v| v.clamp(LOG_STD_MIN, LOG_STD_MAX)));
            if let Some(seeds) = seeds {
                let (m, b) = (r / d.batch, r % d.batch);
                e.seed.extend(std::iter::repeat_n(seeds[m], a));
                e.index.extend((0..a).map(|k| (b * a + k) as u32));
            }
        }
        e
    }
}

/// The element pass of [`sample`]: `ε` (given as zero, or drawn), `u = μ + e^{log σ} ε`,
/// `a = tanh u` and the log-probability term `−ε²/2 − log σ − ln(2π)/2 − ln(sech² u + 1e−6)`.
#[inline(always)]
fn sample_elements(
    e: &Elements,
    counter: u32,
    deterministic: bool,
    acts: &mut [f32],
    eps: &mut [f32],
    terms: &mut [f32],
) {
    if deterministic {
        eps.fill(0.0);
    } else {
        for ((x, &s), &i) in eps.iter_mut().zip(&e.seed).zip(&e.index) {
            *x = normal(s, counter, i);
        }
    }
    for ((((a, t), &x), &mu), &ls) in acts
        .iter_mut()
        .zip(terms.iter_mut())
        .zip(eps.iter())
        .zip(&e.mean)
        .zip(&e.log_std)
    {
        let u = mu + vmath::exp(ls) * x;
        *a = crate::engine::tanh::tanh(u);
        *t = -0.5 * x * x - ls - HALF_LN_2PI - vmath::ln(sech2(u) + TANH_EPS);
    }
}

/// [`sample_elements`] compiled for AVX2 (the same operations, eight lanes at a time).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sample_elements_avx2(
    e: &Elements,
    counter: u32,
    deterministic: bool,
    acts: &mut [f32],
    eps: &mut [f32],
    terms: &mut [f32],
) {
    sample_elements(e, counter, deterministic, acts, eps, terms)
}

/// Samples actions; see [`crate::engine::Backend::policy_sample`]. Rows in parallel.
pub fn sample(
    d: PolicyDims,
    draw: PolicyDraw,
    seeds: &[u32],
    head: &[f32],
    actions: &mut [f32],
    noise: &mut [f32],
    log_prob: &mut [f32],
) {
    sample_with(avx2(), d, draw, seeds, head, actions, noise, log_prob)
}

/// [`sample`] on the AVX2 path or the baseline one.
#[allow(clippy::too_many_arguments)]
fn sample_with(
    use_avx2: bool,
    d: PolicyDims,
    draw: PolicyDraw,
    seeds: &[u32],
    head: &[f32],
    actions: &mut [f32],
    noise: &mut [f32],
    log_prob: &mut [f32],
) {
    let a = d.act_dim;
    let t = ROWS_PER_TASK;
    // rows `c·t ..` of the outputs
    let chunk = |c: usize, acts: &mut [f32], eps: &mut [f32], lps: &mut [f32]| {
        let rows = lps.len();
        let streams = (!draw.deterministic).then_some(seeds);
        let e = Elements::gather(d, head, c * t, rows, streams);
        let mut terms = vec![0.0f32; rows * a];
        let det = draw.deterministic;
        if use_avx2 {
            // SAFETY: `use_avx2` holds only where `avx2()` found AVX2 (never off x86-64)
            #[cfg(target_arch = "x86_64")]
            unsafe {
                sample_elements_avx2(&e, draw.counter, det, acts, eps, &mut terms)
            };
        } else {
            sample_elements(&e, draw.counter, det, acts, eps, &mut terms);
        }
        for (lp, row) in lps.iter_mut().zip(terms.chunks_exact(a)) {
            *lp = row.iter().fold(0.0f32, |s, &v| s + v);
        }
    };
    if d.rows() <= t {
        // a rollout's one row per agent: no hand-off to the pool
        chunk(0, actions, noise, log_prob);
    } else {
        actions
            .par_chunks_mut(t * a)
            .zip(noise.par_chunks_mut(t * a))
            .zip(log_prob.par_chunks_mut(t))
            .enumerate()
            .for_each(|(c, ((acts, eps), lps))| chunk(c, acts, eps, lps));
    }
}

/// The element pass of [`backward`]: `dL/du = dL/da · s + dL/dlogπ · 2a s/(s + 1e−6)` and
/// `σ = e^{log σ}` (`s = sech²(μ + σ ε)`), per element; `glp` is the row's dL/dlogπ per
/// element.
#[inline(always)]
fn backward_elements(
    e: &Elements,
    actions: &[f32],
    noise: &[f32],
    dactions: &[f32],
    glp: &[f32],
    du: &mut [f32],
    sigma: &mut [f32],
) {
    let outs = du.iter_mut().zip(sigma.iter_mut());
    let ins = e
        .mean
        .iter()
        .zip(&e.log_std)
        .zip(noise)
        .zip(actions)
        .zip(dactions)
        .zip(glp);
    for ((du, sd), (((((&mu, &ls), &x), &act), &da), &g)) in outs.zip(ins) {
        let sigma = vmath::exp(ls);
        let s = sech2(mu + sigma * x);
        *du = da * s + g * 2.0 * act * s / (s + TANH_EPS);
        *sd = sigma;
    }
}

/// [`backward_elements`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn backward_elements_avx2(
    e: &Elements,
    actions: &[f32],
    noise: &[f32],
    dactions: &[f32],
    glp: &[f32],
    du: &mut [f32],
    sigma: &mut [f32],
) {
    backward_elements(e, actions, noise, dactions, glp, du, sigma)
}

/// dL/dhead from dL/da and dL/dlogπ (with `s = sech²(u) = 1 − a²`, `u` recomputed from the
/// head and the noise): `dL/du = dL/da · s + dL/dlogπ · 2a s/(s + 1e−6)`, `dL/dmean = dL/du`,
/// `dL/dlog_std = [dL/du · σ ε − dL/dlogπ] · 1{log_std inside the clamp}` (the Gaussian
/// term `−(u−μ)²/2σ²` has zero pathwise gradient under the reparameterisation).
pub fn backward(
    d: PolicyDims,
    head: &[f32],
    actions: &[f32],
    noise: &[f32],
    dactions: &[f32],
    dlog_prob: &[f32],
    dhead: &mut [f32],
) {
    backward_with(avx2(), d, head, actions, noise, dactions, dlog_prob, dhead)
}

/// [`backward`] on the AVX2 path or the baseline one.
#[allow(clippy::too_many_arguments)]
fn backward_with(
    use_avx2: bool,
    d: PolicyDims,
    head: &[f32],
    actions: &[f32],
    noise: &[f32],
    dactions: &[f32],
    dlog_prob: &[f32],
    dhead: &mut [f32],
) {
    let a = d.act_dim;
    let t = ROWS_PER_TASK;
    let chunk = |c: usize, dh: &mut [f32]| {
        let rows = dh.len() / (2 * a);
        let (r0, n) = (c * t, rows * a);
        let e = Elements::gather(d, head, r0, rows, None);
        let at = r0 * a..r0 * a + n;
        let glp: Vec<f32> = dlog_prob[r0..r0 + rows]
            .iter()
            .flat_map(|&g| std::iter::repeat_n(g, a))
            .collect();
        let (mut du, mut se) = (vec![0.0f32; n], vec![0.0f32; n]);
        let (acts, eps, da) = (&actions[at.clone()], &noise[at.clone()], &dactions[at]);
        if use_avx2 {
            // SAFETY: `use_avx2` holds only where `avx2()` found AVX2 (never off x86-64)
            #[cfg(target_arch = "x86_64")]
            unsafe {
                backward_elements_avx2(&e, acts, eps, da, &glp, &mut du, &mut se)
            };
        } else {
            backward_elements(&e, acts, eps, da, &glp, &mut du, &mut se);
        }
        for (i, dr) in dh.chunks_exact_mut(2 * a).enumerate() {
            let g = dlog_prob[r0 + i];
            let raw = &head[(r0 + i) * 2 * a + a..(r0 + i + 1) * 2 * a];
            for k in 0..a {
                let j = i * a + k;
                dr[k] = du[j];
                let inside = (LOG_STD_MIN..=LOG_STD_MAX).contains(&raw[k]);
                dr[a + k] = if inside {
                    du[j] * se[j] * eps[j] - g
                } else {
                    0.0
                };
            }
        }
    };
    if d.rows() <= t {
        chunk(0, dhead);
    } else {
        dhead
            .par_chunks_mut(t * 2 * a)
            .enumerate()
            .for_each(|(c, dh)| chunk(c, dh));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::testing::uniform;

    /// The AVX2 build of the element passes gives the baseline build's bits, for a draw, a
    /// deterministic head and the backward, with rows that do and do not fill a task.
    #[test]
    fn the_avx2_path_gives_the_baseline_bits() {
        if !avx2() {
            crate::engine::testing::skip("no AVX2 on this CPU: only the baseline path runs");
            return;
        }
        for (models, batch) in [(3, 100), (1, 5)] {
            let d = PolicyDims {
                models,
                batch,
                act_dim: 6,
            };
            let (n, rows) = (d.rows() * 6, d.rows());
            // log-stds beyond the clamp on both sides, means into tanh's saturation
            let head = uniform(1, 2 * n, -25.0, 25.0);
            let seeds: Vec<u32> = (0..models as u32).map(|m| 17 + m).collect();
            for deterministic in [false, true] {
                let draw = PolicyDraw {
                    counter: 9,
                    deterministic,
                };
                let run = |avx: bool| {
                    let (mut a, mut e, mut lp) = (vec![0.0; n], vec![0.0; n], vec![0.0; rows]);
                    sample_with(avx, d, draw, &seeds, &head, &mut a, &mut e, &mut lp);
                    let da = uniform(2, n, -1.0, 1.0);
                    let dlp = uniform(3, rows, -1.0, 1.0);
                    let mut dh = vec![0.0; 2 * n];
                    backward_with(avx, d, &head, &a, &e, &da, &dlp, &mut dh);
                    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    (bits(&a), bits(&e), bits(&lp), bits(&dh))
                };
                assert_eq!(
                    run(true),
                    run(false),
                    "{d:?}, deterministic {deterministic}"
                );
            }
        }
    }

    /// The log-probability is the Gaussian's at ε less the squash's log-Jacobian, summed over
    /// a row (f64 reference of the element formula).
    #[test]
    fn log_prob_matches_its_formula() {
        let d = PolicyDims {
            models: 2,
            batch: 70,
            act_dim: 3,
        };
        let (n, rows) = (d.rows() * 3, d.rows());
        let head = uniform(4, 2 * n, -3.0, 1.5);
        let draw = PolicyDraw {
            counter: 1,
            deterministic: false,
        };
        let (mut a, mut e, mut lp) = (vec![0.0; n], vec![0.0; n], vec![0.0; rows]);
        sample(d, draw, &[5, 6], &head, &mut a, &mut e, &mut lp);
        for r in 0..rows {
            let mut want = 0.0f64;
            for k in 0..3 {
                let (mu, ls) = (head[r * 6 + k] as f64, head[r * 6 + 3 + k] as f64);
                let x = e[r * 3 + k] as f64;
                let u = mu + ls.exp() * x;
                assert!((a[r * 3 + k] as f64 - u.tanh()).abs() < 1e-6);
                let sech2 = 1.0 / u.cosh().powi(2);
                want += -0.5 * x * x
                    - ls
                    - 0.5 * (std::f64::consts::TAU).ln()
                    - (sech2 + TANH_EPS as f64).ln();
            }
            assert!(
                (lp[r] as f64 - want).abs() < 1e-4 * want.abs().max(1.0),
                "row {r}"
            );
        }
    }
}
