//! TraIRL's elementwise pieces (baselines.md §6): the reparameterised Gaussian with its KL,
//! the gradient penalty's elementwise steps, the reward clamp with its gradient mask, the
//! f-IRL covariance weights and the global gradient-norm clip. Each is a plain host function
//! on row-major slices — the reference *and* the implementation on every backend: the GEMMs
//! around them run on the backend ([`super::model`]), these run on the host between them
//! (a read and an upload of a few thousand floats per call; no WGSL version).

/// The clamp of log σ² before `exp` (baselines.md §2.4).
pub const LOG_VAR_CLAMP: f32 = 10.0;

/// Reparameterised sample and KL of a diagonal Gaussian, forward. `mu, log_var, eps: (n, d)`:
/// `lv = clamp(log_var, ±LOG_VAR_CLAMP)`, `z = μ + e^{lv/2} ⊙ ε` `(n, d)` and, per row,
/// `KL(N(μ, e^{lv}) ‖ N(0, I)) = ½ Σ_j (μ_j² + e^{lv_j} − lv_j − 1)` `(n,)`.
pub fn vae_sample_kl(mu: &[f32], log_var: &[f32], eps: &[f32], d: usize) -> (Vec<f32>, Vec<f32>) {
    debug_assert!(mu.len() == log_var.len() && mu.len() == eps.len());
    let mut z = vec![0.0; mu.len()];
    let mut kl = vec![0.0; mu.len() / d];
    for (i, k) in kl.iter_mut().enumerate() {
        for j in i * d..(i + 1) * d {
            let lv = log_var[j].clamp(-LOG_VAR_CLAMP, LOG_VAR_CLAMP);
            let var = lv.exp();
            z[j] = mu[j] + (0.5 * lv).exp() * eps[j];
            *k += 0.5 * (mu[j] * mu[j] + var - lv - 1.0);
        }
    }
    (z, kl)
}

/// Backward of [`vae_sample_kl`] for `L = Σ dz·z + w_kl Σ_rows KL`: from `dz: (n, d)` writes
/// `dμ = dz + w_kl μ` and `dlog σ² = [dz ⊙ ½ σ ε + w_kl ½ (e^{lv} − 1)] ⊙ 1(|log σ²| < clamp)`
/// (the clamp passes no gradient where it is active).
pub fn vae_sample_kl_backward(
    mu: &[f32],
    log_var: &[f32],
    eps: &[f32],
    dz: &[f32],
    w_kl: f32,
) -> (Vec<f32>, Vec<f32>) {
    let mut dmu = vec![0.0; mu.len()];
    let mut dlv = vec![0.0; mu.len()];
    for j in 0..mu.len() {
        dmu[j] = dz[j] + w_kl * mu[j];
        if log_var[j].abs() < LOG_VAR_CLAMP {
            let lv = log_var[j];
            let sigma = (0.5 * lv).exp();
            dlv[j] = dz[j] * 0.5 * sigma * eps[j] + w_kl * 0.5 * (lv.exp() - 1.0);
        }
    }
    (dmu, dlv)
}

/// Clamps `x` to ±`c` in place; returns the gradient mask `1(|x| < c)` (f-IRL's reward
/// `clamp_magnitude`: no gradient beyond the clamp).
pub fn clamp_with_mask(x: &mut [f32], c: f32) -> Vec<f32> {
    x.iter_mut()
        .map(|v| {
            let inside = v.abs() < c;
            *v = v.clamp(-c, c);
            f32::from(u8::from(inside))
        })
        .collect()
}

/// The WGAN-GP penalty on input gradients `g: (n, d)`: `P = 1/n Σ_i (‖g_i‖ − 1)²`, and
/// `ḡ = weight · ∂P/∂g = weight · 2 (‖g_i‖ − 1) g_i / (‖g_i‖ n)` (0 where `g_i = 0`).
pub fn penalty_outer(g: &[f32], d: usize, weight: f32) -> (f32, Vec<f32>) {
    let n = g.len() / d;
    let mut p = 0.0f64;
    let mut gbar = vec![0.0; g.len()];
    for i in 0..n {
        let row = &g[i * d..(i + 1) * d];
        let norm = row.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
        p += (norm - 1.0).powi(2);
        if norm > 0.0 {
            let s = weight as f64 * 2.0 * (norm - 1.0) / (norm * n as f64);
            for (o, &x) in gbar[i * d..(i + 1) * d].iter_mut().zip(row) {
                *o = (s * x as f64) as f32;
            }
        }
    }
    ((p / n as f64) as f32, gbar)
}

/// `1 − h²`, the tanh derivative from its output.
pub fn tanh_slope(h: &[f32]) -> Vec<f32> {
    h.iter().map(|&x| 1.0 - x * x).collect()
}

/// `a ⊙ b`.
pub fn mul(a: &[f32], b: &[f32]) -> Vec<f32> {
    a.iter().zip(b).map(|(x, y)| x * y).collect()
}

/// Through `s = 1 − h²` and `h = tanh(a)`: `ā = −2 h ⊙ s̄ ⊙ (1 − h²)` (the penalty's second
/// derivative of tanh, baselines.md §6.1).
pub fn tanh_slope_backward(h: &[f32], s_bar: &[f32]) -> Vec<f32> {
    h.iter()
        .zip(s_bar)
        .map(|(&h, &sb)| -2.0 * h * sb * (1.0 - h * h))
        .collect()
}

/// f-IRL's W1 covariance surrogate of one context (`twni2016/f-IRL:firl/divs/ipm.py`):
/// `C_n = −Σ_t D(z_{n,t})` per trajectory of `lens`, `L_F = [1/N Σ_n C_n R_n − C̄ R̄] / T`
/// with `R_n = Σ_t r(z_{n,t})`. Returns the per-state weights `w_{n,t} = λ (C_n − C̄)/(N T)`
/// (so `λ L_F = Σ w r` and `∂(λ L_F)/∂r_{n,t} = w_{n,t}`), trajectory by trajectory.
pub fn covariance_weights(critic: &[f32], lens: &[usize], horizon: usize, lambda: f32) -> Vec<f32> {
    debug_assert_eq!(critic.len(), lens.iter().sum::<usize>());
    let n = lens.len();
    let mut costs = Vec::with_capacity(n);
    let mut at = 0;
    for &l in lens {
        costs.push(-critic[at..at + l].iter().map(|&x| x as f64).sum::<f64>());
        at += l;
    }
    let mean = costs.iter().sum::<f64>() / n as f64;
    let mut w = Vec::with_capacity(critic.len());
    for (&c, &l) in costs.iter().zip(lens) {
        let v = lambda as f64 * (c - mean) / (n as f64 * horizon as f64);
        w.extend(std::iter::repeat_n(v as f32, l));
    }
    w
}

/// Scales `grads` so that their L2 norm is at most `max` (0: no clip); returns the norm
/// before (torch's `clip_grad_norm_`).
pub fn clip_grad_norm(grads: &mut [f32], max: f32) -> f32 {
    let norm = grads
        .iter()
        .map(|&x| (x as f64).powi(2))
        .sum::<f64>()
        .sqrt() as f32;
    if max > 0.0 && norm > max {
        let s = max / (norm + 1e-6);
        grads.iter_mut().for_each(|g| *g *= s);
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::testing::{assert_close, uniform};

    const TOL: crate::engine::testing::Tol = crate::engine::testing::TOL_FD;

    /// The VAE pieces' backward against central differences of `Σ c⊙z + w Σ KL`; a
    /// log-variance beyond the clamp gets no gradient.
    #[test]
    fn vae_sample_kl_backward_matches_finite_differences() {
        let (n, d) = (5, 3);
        let mu = uniform(1, n * d, -1.5, 1.5);
        let lv = uniform(2, n * d, -2.0, 2.0);
        let eps = uniform(3, n * d, -2.0, 2.0);
        let c = uniform(4, n * d, -1.0, 1.0);
        let w = 0.3;
        let f = |mu: &[f32], lv: &[f32]| -> f64 {
            let (z, kl) = vae_sample_kl(mu, lv, &eps, d);
            z.iter().zip(&c).map(|(a, b)| (a * b) as f64).sum::<f64>()
                + w as f64 * kl.iter().map(|&k| k as f64).sum::<f64>()
        };
        let (dmu, dlv) = vae_sample_kl_backward(&mu, &lv, &eps, &c, w);
        let h = 1e-3;
        let fd = |which: usize, j: usize| {
            let (mut a, mut b) = (mu.clone(), lv.clone());
            let (mut a2, mut b2) = (mu.clone(), lv.clone());
            if which == 0 {
                a[j] += h;
                a2[j] -= h;
            } else {
                b[j] += h;
                b2[j] -= h;
            }
            (f(&a, &b) - f(&a2, &b2)) / (2.0 * h as f64)
        };
        let want_mu: Vec<f64> = (0..n * d).map(|j| fd(0, j)).collect();
        let want_lv: Vec<f64> = (0..n * d).map(|j| fd(1, j)).collect();
        assert_close("dmu", &dmu, &want_mu, TOL);
        assert_close("dlog_var", &dlv, &want_lv, TOL);
        // beyond the clamp: z and KL do not move with log σ², and no gradient passes
        let at = |lv: f32| vae_sample_kl(&[0.3], &[lv], &[1.2], 1);
        assert_eq!(at(11.0), at(11.5));
        assert_eq!(
            vae_sample_kl_backward(&[0.3], &[11.0], &[1.2], &[0.7], w).1,
            [0.0]
        );
        // the sample and KL themselves
        let (z, kl) = vae_sample_kl(&[0.5], &[0.0], &[2.0], 1);
        assert_eq!((z[0], kl[0]), (2.5, 0.125));
    }

    #[test]
    fn penalty_outer_matches_finite_differences() {
        let (n, d) = (4, 3);
        let mut g = uniform(7, n * d, -1.0, 1.0);
        g[3..6].iter_mut().for_each(|x| *x = 0.0);
        let (p, gbar) = penalty_outer(&g, d, 2.0);
        let h = 1e-3;
        let want: Vec<f64> = (0..n * d)
            .map(|j| {
                if (3..6).contains(&j) {
                    return 0.0; // ‖g‖ = 0: not differentiable, 0 by convention
                }
                let (mut a, mut b) = (g.clone(), g.clone());
                a[j] += h;
                b[j] -= h;
                2.0 * (penalty_outer(&a, d, 1.0).0 - penalty_outer(&b, d, 1.0).0) as f64
                    / (2.0 * h as f64)
            })
            .collect();
        assert_close("gbar", &gbar, &want, TOL);
        assert!(p > 0.0);
    }

    #[test]
    fn covariance_weights_are_the_gradient_of_the_surrogate() {
        let lens = [3, 1, 2];
        let d = uniform(9, 6, -1.0, 1.0);
        let r = uniform(10, 6, -1.0, 1.0);
        let (t, lam) = (7, 0.5);
        let w = covariance_weights(&d, &lens, t, lam);
        // L_F = [1/N Σ C_n R_n − C̄ R̄] / T, computed directly
        let surrogate = |r: &[f32]| {
            let (mut c, mut rs, mut at) = (vec![], vec![], 0);
            for &l in &lens {
                c.push(-d[at..at + l].iter().map(|&x| x as f64).sum::<f64>());
                rs.push(r[at..at + l].iter().map(|&x| x as f64).sum::<f64>());
                at += l;
            }
            let n = lens.len() as f64;
            let cr = c.iter().zip(&rs).map(|(a, b)| a * b).sum::<f64>() / n;
            let (cm, rm) = (c.iter().sum::<f64>() / n, rs.iter().sum::<f64>() / n);
            lam as f64 * (cr - cm * rm) / t as f64
        };
        let direct: f64 = w.iter().zip(&r).map(|(a, b)| (a * b) as f64).sum();
        assert!(
            (direct - surrogate(&r)).abs() < 1e-6,
            "{direct} {}",
            surrogate(&r)
        );
        let h = 1e-2;
        let want: Vec<f64> = (0..6)
            .map(|j| {
                let (mut a, mut b) = (r.clone(), r.clone());
                a[j] += h;
                b[j] -= h;
                (surrogate(&a) - surrogate(&b)) / (2.0 * h as f64)
            })
            .collect();
        assert_close("weights", &w, &want, crate::engine::testing::TOL_ELEM);
    }

    #[test]
    fn clamp_mask_and_grad_clip() {
        let mut x = [-12.0, 3.0, 10.0, 9.5];
        assert_eq!(clamp_with_mask(&mut x, 10.0), vec![0.0, 1.0, 0.0, 1.0]);
        assert_eq!(x, [-10.0, 3.0, 10.0, 9.5]);
        let mut g = [3.0, 4.0];
        assert_eq!(clip_grad_norm(&mut g, 1.0), 5.0);
        assert!((g[0] - 0.6).abs() < 1e-5 && (g[1] - 0.8).abs() < 1e-5);
        let mut g = [0.3, 0.4];
        clip_grad_norm(&mut g, 1.0);
        assert_eq!(g, [0.3, 0.4]);
        let s = tanh_slope_backward(&[0.5], &[1.0]);
        assert!((s[0] - (-2.0 * 0.5 * 0.75)).abs() < 1e-7);
    }
}
