//! CPU reference of the baselines' elementwise pieces (`docs/methods.md`): TraIRL's
//! reparameterised Gaussian with its per-row KL and their backward, the reward
//! clamp with its gradient mask, the gradient penalty's tanh slope, products, outer
//! piece and interpolates, and SFM's clipped target-policy noise and twin-mean SF TD
//! target. Plain sequential loops on row-major slices: these are the implementations
//! the TraIRL and SFM runs on the CPU backend have always used (the same f32 operations in
//! the same order), and the WGSL versions in `shaders/baselines.wgsl` follow them.
//!
//! Reductions over a whole batch stay on the host, next to the models that use them: the
//! f-IRL covariance weights and the global gradient-norm clip (`irl::methods::trairl::ops`), the
//! telescoped and expert successor features, their EMA and the SF-gap objective
//! (`irl::methods::sfm::ops`). Each is a sum over a whole batch or parameter buffer into a few values
//! that the host needs anyway (for the next upload, the Adam step's scale, a log line); a
//! one-workgroup reduction kernel per call would not save the read.

use crate::engine::shapes::LOG_VAR_CLAMP;

/// Reparameterised sample and KL of a diagonal Gaussian. `mu, log_var, eps, z: (rows, dim)`,
/// `kl: (rows,)`: `lv = clamp(log σ², ±LOG_VAR_CLAMP)`, `z = μ + e^{lv/2} ⊙ ε` and
/// `kl[i] = ½ Σ_j (μ_ij² + e^{lv_ij} − lv_ij − 1)`, `KL(N(μ, e^{lv}) ‖ N(0, I))` of row i.
pub fn vae_sample_kl(
    dim: usize,
    mu: &[f32],
    log_var: &[f32],
    eps: &[f32],
    z: &mut [f32],
    kl: &mut [f32],
) {
    for (i, k) in kl.iter_mut().enumerate() {
        *k = 0.0;
        for j in i * dim..(i + 1) * dim {
            let lv = log_var[j].clamp(-LOG_VAR_CLAMP, LOG_VAR_CLAMP);
            let var = lv.exp();
            z[j] = mu[j] + (0.5 * lv).exp() * eps[j];
            *k += 0.5 * (mu[j] * mu[j] + var - lv - 1.0);
        }
    }
}

/// Backward of [`vae_sample_kl`] for `L = Σ dz ⊙ z + w_kl Σ_rows kl` (all `(rows, dim)`):
/// `dμ = dz + w_kl μ` and `dlog σ² = [dz ⊙ ½ σ ⊙ ε + w_kl ½ (e^{lv} − 1)] ⊙ 1(|log σ²| < clamp)`
/// (the clamp passes no gradient where it is active).
pub fn vae_sample_kl_backward(
    w_kl: f32,
    mu: &[f32],
    log_var: &[f32],
    eps: &[f32],
    dz: &[f32],
    dmu: &mut [f32],
    dlog_var: &mut [f32],
) {
    for j in 0..mu.len() {
        dmu[j] = dz[j] + w_kl * mu[j];
        dlog_var[j] = if log_var[j].abs() < LOG_VAR_CLAMP {
            let lv = log_var[j];
            let sigma = (0.5 * lv).exp();
            dz[j] * 0.5 * sigma * eps[j] + w_kl * 0.5 * (lv.exp() - 1.0)
        } else {
            0.0
        };
    }
}

/// Clamps `x` to ±`bound` in place and writes the gradient mask `1(|x| < bound)` (f-IRL's
/// reward `clamp_magnitude`: no gradient beyond the clamp). `x, mask: (n,)`.
pub fn clamp_with_mask(bound: f32, x: &mut [f32], mask: &mut [f32]) {
    for (v, m) in x.iter_mut().zip(mask) {
        *m = f32::from(u8::from(v.abs() < bound));
        *v = v.clamp(-bound, bound);
    }
}

/// `s = 1 − h²`, the tanh derivative from its output `h = tanh(a)`.
pub fn tanh_slope(h: &[f32], s: &mut [f32]) {
    for (o, &x) in s.iter_mut().zip(h) {
        *o = 1.0 - x * x;
    }
}

/// Through `s = 1 − h²` and `h = tanh(a)`: `ā = −2 h ⊙ s̄ ⊙ (1 − h²)` (the tanh's second
/// derivative in the penalty's reverse pass, `docs/methods.md`).
pub fn tanh_slope_backward(h: &[f32], s_bar: &[f32], a_bar: &mut [f32]) {
    for ((o, &h), &sb) in a_bar.iter_mut().zip(h).zip(s_bar) {
        *o = -2.0 * h * sb * (1.0 - h * h);
    }
}

/// `out = a ⊙ b`.
pub fn mul(a: &[f32], b: &[f32], out: &mut [f32]) {
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        *o = x * y;
    }
}

/// `y += (α a) ⊙ b` (with α = −2, `h̄ −= 2 h ⊙ s̄`: the backward of `s = 1 − h²` into `h`).
pub fn add_mul(alpha: f32, a: &[f32], b: &[f32], y: &mut [f32]) {
    for ((o, &x), &v) in y.iter_mut().zip(a).zip(b) {
        *o += alpha * x * v;
    }
}

/// `x ← α x`.
pub fn scale(alpha: f32, x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v *= alpha);
}

/// The WGAN-GP penalty on input gradients `g: (rows, dim)`: returns
/// `P = 1/rows Σ_i (‖g_i‖ − 1)²` and writes `ḡ = weight · ∂P/∂g =
/// weight · 2 (‖g_i‖ − 1) g_i / (‖g_i‖ rows)` (0 where `g_i = 0`), in f64 within.
pub fn penalty_outer(dim: usize, weight: f32, g: &[f32], gbar: &mut [f32]) -> f32 {
    let n = g.len() / dim;
    let mut p = 0.0f64;
    for (row, out) in g.chunks_exact(dim).zip(gbar.chunks_exact_mut(dim)) {
        let norm = row.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
        p += (norm - 1.0).powi(2);
        if norm > 0.0 {
            let s = weight as f64 * 2.0 * (norm - 1.0) / (norm * n as f64);
            for (o, &x) in out.iter_mut().zip(row) {
                *o = (s * x as f64) as f32;
            }
        } else {
            out.fill(0.0);
        }
    }
    (p / n as f64) as f32
}

/// Row interpolation `out_i = α_i a_i + (1 − α_i) b_i`. `alpha: (rows,)`, `a, b, out:
/// (rows, dim)` (the penalty's points ẑ = α z̄_E + (1 − α) z̄_L, `docs/methods.md`).
pub fn lerp_rows(dim: usize, alpha: &[f32], a: &[f32], b: &[f32], out: &mut [f32]) {
    for (i, &t) in alpha.iter().enumerate() {
        for j in i * dim..(i + 1) * dim {
            out[j] = t * a[j] + (1.0 - t) * b[j];
        }
    }
}

/// TD3's target-policy smoothing `out = clip(a + clip(σ n, −c, c), −1, 1)` with `n ~ N(0, 1)`
/// given. `actions, noise, out: (n,)`.
pub fn smooth_target_actions(
    sigma: f32,
    clip: f32,
    actions: &[f32],
    noise: &[f32],
    out: &mut [f32],
) {
    for ((o, &a), &n) in out.iter_mut().zip(actions).zip(noise) {
        *o = (a + (sigma * n).clamp(-clip, clip)).clamp(-1.0, 1.0);
    }
}

/// The SF TD target `y = φ + γ_i · ½ (ψ̄₁ + ψ̄₂)`: the **mean** of the twin targets, with
/// the per-row discount `γ_i = γ (1 − term_i)` (`sfm_td3.py` l. 340–380, `docs/methods.md`).
/// `phi, next1, next2, y: (rows, dim)`, `discount: (rows,)`.
pub fn sf_td_target(
    dim: usize,
    phi: &[f32],
    next1: &[f32],
    next2: &[f32],
    discount: &[f32],
    y: &mut [f32],
) {
    for (i, &g) in discount.iter().enumerate() {
        for j in i * dim..(i + 1) * dim {
            y[j] = phi[j] + g * 0.5 * (next1[j] + next2[j]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sample_and_kl_of_one_value() {
        let (mut z, mut kl) = ([0.0], [9.0]);
        vae_sample_kl(1, &[0.5], &[0.0], &[2.0], &mut z, &mut kl);
        assert_eq!((z[0], kl[0]), (2.5, 0.125));
    }

    /// Beyond the clamp z and KL do not move with log σ², and no gradient passes.
    #[test]
    fn log_variance_beyond_the_clamp_passes_no_gradient() {
        let at = |lv: f32| {
            let (mut z, mut kl) = ([0.0], [0.0]);
            vae_sample_kl(1, &[0.3], &[lv], &[1.2], &mut z, &mut kl);
            (z, kl)
        };
        assert_eq!(at(11.0), at(11.5));
        assert_eq!(at(-11.0), at(-10.5));
        let (mut dmu, mut dlv) = ([0.0], [5.0]);
        vae_sample_kl_backward(0.3, &[0.3], &[11.0], &[1.2], &[0.7], &mut dmu, &mut dlv);
        assert_eq!((dmu[0], dlv[0]), (0.7 + 0.3 * 0.3, 0.0));
    }

    #[test]
    fn clamp_writes_the_mask_of_its_input() {
        let mut x = [-12.0, 3.0, 10.0, 9.5];
        let mut mask = [7.0; 4];
        clamp_with_mask(10.0, &mut x, &mut mask);
        assert_eq!(mask, [0.0, 1.0, 0.0, 1.0]);
        assert_eq!(x, [-10.0, 3.0, 10.0, 9.5]);
    }

    #[test]
    fn tanh_slope_and_its_backward() {
        let mut s = [0.0];
        tanh_slope(&[0.5], &mut s);
        assert_eq!(s, [0.75]);
        tanh_slope_backward(&[0.5], &[1.0], &mut s);
        assert_eq!(s, [-2.0 * 0.5 * 0.75]);
        let mut y = [1.0];
        add_mul(-2.0, &[0.5], &[3.0], &mut y);
        assert_eq!(y, [-2.0]);
    }

    #[test]
    fn penalty_of_a_zero_row_has_no_gradient() {
        let mut gbar = [9.0; 4];
        // rows (3, 4) with ‖g‖ = 5 and (0, 0): P = ((5 − 1)² + 1) / 2
        let p = penalty_outer(2, 1.0, &[3.0, 4.0, 0.0, 0.0], &mut gbar);
        assert_eq!(p, 8.5);
        assert_eq!(&gbar[2..], [0.0, 0.0]);
        let s = 2.0 * 4.0 / (5.0 * 2.0);
        assert_eq!(&gbar[..2], [(s * 3.0) as f32, (s * 4.0) as f32]);
    }

    #[test]
    fn target_noise_is_clipped_then_the_action() {
        let mut a = [0.0; 3];
        smooth_target_actions(0.2, 0.5, &[0.9, -0.2, 0.0], &[3.0, -10.0, 1.0], &mut a);
        assert_eq!(a, [1.0, -0.7, 0.2]);
    }

    #[test]
    fn td_target_is_the_twin_mean_and_a_zero_discount_stops_the_bootstrap() {
        let mut y = [0.0; 4];
        sf_td_target(
            2,
            &[1.0, 2.0, 1.0, 2.0],
            &[10.0, 0.0, 10.0, 0.0],
            &[20.0, 4.0, 20.0, 4.0],
            &[0.5, 0.0],
            &mut y,
        );
        assert_eq!(y, [1.0 + 0.5 * 15.0, 2.0 + 0.5 * 2.0, 1.0, 2.0]);
    }

    #[test]
    fn interpolation_weights_each_row() {
        let mut out = [0.0; 4];
        lerp_rows(
            2,
            &[1.0, 0.25],
            &[1.0, 2.0, 4.0, 8.0],
            &[0.0, 0.0, 0.0, 4.0],
            &mut out,
        );
        assert_eq!(out, [1.0, 2.0, 1.0, 5.0]);
    }
}
