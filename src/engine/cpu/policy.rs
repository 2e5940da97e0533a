//! CPU tanh-squashed Gaussian policy head (SB3 `SquashedDiagGaussianDistribution`) and its
//! reparameterised backward.

use crate::engine::rng::normal;
use crate::engine::shapes::{PolicyDims, PolicyDraw, LOG_STD_MAX, LOG_STD_MIN, TANH_EPS};

/// |u| beyond which [`sech2`] is taken as 0 (same constant in the WGSL kernels).
pub const SECH2_ZERO_BEYOND: f32 = 20.0;

/// `ln(2π) / 2`.
pub const HALF_LN_2PI: f32 = 0.918_938_5;

/// `1 − tanh(u)² = sech²(u) = 4t/(1+t)²` with `t = e^{−2|u|}`: the well-conditioned form of
/// SB3's `1 − a²` (which loses all digits as `a → ±1` and then differs across platforms).
/// Past |u| = [`SECH2_ZERO_BEYOND`] it is 0: sech²(20) ≈ 1.7e−17 no longer changes
/// `sech² + 1e−6` in f32, and saturated policies would otherwise compute with denormals
/// (`t` underflows for |u| > 43), which is very slow on x86.
#[inline(always)]
pub fn sech2(u: f32) -> f32 {
    if u.abs() > SECH2_ZERO_BEYOND {
        return 0.0;
    }
    let t = (-2.0 * u.abs()).exp();
    4.0 * t / ((1.0 + t) * (1.0 + t))
}

/// Samples actions; see [`crate::engine::Backend::policy_sample`].
pub fn sample(
    d: PolicyDims,
    draw: PolicyDraw,
    seeds: &[u32],
    head: &[f32],
    actions: &mut [f32],
    noise: &mut [f32],
    log_prob: &mut [f32],
) {
    let a = d.act_dim;
    for r in 0..d.rows() {
        let h = &head[r * 2 * a..(r + 1) * 2 * a];
        let mut lp = 0.0f32;
        for k in 0..a {
            let idx = r * a + k;
            let ls = h[a + k].clamp(LOG_STD_MIN, LOG_STD_MAX);
            let eps = if draw.deterministic {
                0.0
            } else {
                normal(
                    seeds[r / d.batch],
                    draw.counter,
                    (idx % (d.batch * a)) as u32,
                )
            };
            let u = h[k] + ls.exp() * eps;
            // the rational tanh of the tanh layers: libm's tanhf was ≈ 14% of a quick epoch
            actions[idx] = crate::engine::tanh::tanh(u);
            noise[idx] = eps;
            lp += -0.5 * eps * eps - ls - HALF_LN_2PI - (sech2(u) + TANH_EPS).ln();
        }
        log_prob[r] = lp;
    }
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
    let a = d.act_dim;
    for r in 0..d.rows() {
        let h = &head[r * 2 * a..(r + 1) * 2 * a];
        let glp = dlog_prob[r];
        for k in 0..a {
            let idx = r * a + k;
            let act = actions[idx];
            let raw = h[a + k];
            let ls = raw.clamp(LOG_STD_MIN, LOG_STD_MAX);
            let s = sech2(h[k] + ls.exp() * noise[idx]);
            let du = dactions[idx] * s + glp * 2.0 * act * s / (s + TANH_EPS);
            let inside = (LOG_STD_MIN..=LOG_STD_MAX).contains(&raw);
            dhead[r * 2 * a + k] = du;
            dhead[r * 2 * a + a + k] = if inside {
                du * ls.exp() * noise[idx] - glp
            } else {
                0.0
            };
        }
    }
}
