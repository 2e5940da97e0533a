//! SFM's host-side pieces (`docs/methods.md`): the telescoped learner SF, the
//! expert successor feature of a (possibly truncated) demo trajectory, the debiased EMA, the
//! actor's upstream gradient, the SF-gap objective and the implied reward. Each is a pure
//! function. TD3's clipped target noise and the twin-mean vector TD target are elementwise
//! [`crate::engine::Backend`] kernels (`smooth_target_actions`, `sf_td_target`).
//!
//! These stay on the host: the telescoped SF and the expert SF reduce a whole batch or demo
//! window to one `d`-vector per context, which the host EMA (kept in f64 and checkpointed)
//! folds in; the upstream gradient and the implied reward are made from that host-side
//! direction `w = ψ^E − ψ̃^π` `(M, d)`.

/// The learner's start-state SF of one context by telescoping over its replay rows
/// (`sfm_td3.py` l. 283–330): `ψ̂^π = mean_B[ψ₁(s, π(s)) − γ (1 − term) ψ̄₁(s′, π(s′))] / (1 − γ)`.
/// `now, next: (B, d)`.
pub fn telescoped_sf(
    now: &[f32],
    next: &[f32],
    terminated: &[bool],
    gamma: f32,
    d: usize,
) -> Vec<f64> {
    let rows = terminated.len();
    let mut out = vec![0.0f64; d];
    for (i, &t) in terminated.iter().enumerate() {
        let g = if t { 0.0 } else { gamma as f64 };
        for j in 0..d {
            out[j] += now[i * d + j] as f64 - g * next[i * d + j] as f64;
        }
    }
    let scale = 1.0 / (rows as f64 * (1.0 - gamma as f64));
    out.iter_mut().for_each(|v| *v *= scale);
    out
}

/// The expert SF of one demo window `phi: (L, d)` that starts at t = 0, bootstrapped at its
/// last state (`docs/methods.md`): `Σ_{t=0}^{L−2} γ^t φ(s_t) + γ^{L−1} ψ₁(s_{L−1}, π(s_{L−1}))`.
/// With the target prefix (L = 201) this is the repo's truncation trick at a shorter length.
pub fn expert_sf(phi: &[f32], bootstrap: &[f32], gamma: f32, d: usize) -> Vec<f64> {
    let len = phi.len() / d;
    assert!(len >= 1, "an expert window needs at least one state");
    let mut out = vec![0.0f64; d];
    let mut w = 1.0f64;
    for t in 0..len - 1 {
        for j in 0..d {
            out[j] += w * phi[t * d + j] as f64;
        }
        w *= gamma as f64;
    }
    for j in 0..d {
        out[j] += w * bootstrap[j] as f64;
    }
    out
}

/// An exponential moving average `m ← β m + (1 − β) x`, read debiased by `1 − β^n`
/// (`common/utils.py:update_ema` of the SFM repo).
#[derive(Clone, Debug, PartialEq)]
pub struct Ema {
    pub beta: f64,
    pub sum: Vec<f64>,
    /// Updates so far.
    pub n: u32,
}

impl Ema {
    pub fn new(beta: f64, d: usize) -> Self {
        Ema {
            beta,
            sum: vec![0.0; d],
            n: 0,
        }
    }

    pub fn update(&mut self, x: &[f64]) {
        for (m, &v) in self.sum.iter_mut().zip(x) {
            *m = self.beta * *m + (1.0 - self.beta) * v;
        }
        self.n += 1;
    }

    /// The debiased average (zeros before the first update).
    pub fn value(&self) -> Vec<f64> {
        if self.n == 0 {
            return vec![0.0; self.sum.len()];
        }
        let c = 1.0 - self.beta.powi(self.n as i32);
        self.sum.iter().map(|m| m / c).collect()
    }
}

/// The actor's upstream gradient at `ψ₁(s, π(s))` of the semi-gradient SF-gap objective
/// (`sfm_sac.py` l. 409), for `B` rows per model:
///
/// ```text
/// L_π = (1−γ)² Σ_j w_j (ψ^E_j − ψ̂^π_j),  w = ψ^E − ψ̃^π (no gradient)
/// ∂L_π/∂ψ₁(s_i, π(s_i))_j = −(1 − γ) w_j / B
/// ```
///
/// `w: (M, d)` → `(M, B, d)`.
pub fn actor_upstream(w: &[f64], models: usize, batch: usize, gamma: f32, d: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; models * batch * d];
    let s = -(1.0 - gamma as f64) / batch as f64;
    for m in 0..models {
        for i in 0..batch {
            for j in 0..d {
                out[(m * batch + i) * d + j] = (s * w[m * d + j]) as f32;
            }
        }
    }
    out
}

/// The semi-gradient objective's value for one model (for logging and finite differences):
/// `(1−γ)² Σ_j w_j (ψ^E_j − ψ̂^π_j)`.
pub fn gap_objective(w: &[f64], expert: &[f64], learner: &[f64], gamma: f32) -> f64 {
    let g = 1.0 - gamma as f64;
    g * g
        * w.iter()
            .zip(expert.iter().zip(learner))
            .map(|(w, (e, l))| w * (e - l))
            .sum::<f64>()
}

/// SFM's implied reward of states with features `phi: (n, d)` in one context,
/// `r̃(s) = (ψ^E − ψ̃^π)ᵀ φ(s)` (`docs/methods.md`): the reward the actor's DPG follows.
pub fn implied_reward(w: &[f64], phi: &[f32], d: usize) -> Vec<f32> {
    phi.chunks_exact(d)
        .map(|row| row.iter().zip(w).map(|(&p, &w)| p as f64 * w).sum::<f64>() as f32)
        .collect()
}

/// [`implied_reward`] of rows in their own contexts: `phi: (n, d)`, `contexts: (n,)`, `w:
/// (M, d)` the direction ψ^E_k − ψ̃^π_k of every context.
pub fn implied_rewards(w: &[f64], phi: &[f32], contexts: &[u32], d: usize) -> Vec<f32> {
    phi.chunks_exact(d)
        .zip(contexts)
        .map(|(p, &k)| {
            let k = k as usize;
            implied_reward(&w[k * d..(k + 1) * d], p, d)[0]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expert_sf_of_a_constant_feature_is_its_discounted_value() {
        // φ ≡ 1 and the bootstrap the exact tail value 1/(1−γ): Σ = 1/(1−γ)
        let gamma = 0.9f32;
        let phi = vec![1.0f32; 50];
        let tail = 1.0 / (1.0 - gamma);
        let sf = expert_sf(&phi, &[tail], gamma, 1);
        assert!((sf[0] - 10.0).abs() < 1e-4, "{sf:?}");
        // a window of one state is its bootstrap alone
        assert_eq!(expert_sf(&[5.0], &[3.0], gamma, 1), vec![3.0]);
    }

    #[test]
    fn telescoping_a_constant_sf_gives_it_back() {
        let gamma = 0.99f32;
        let v = vec![100.0f32; 6];
        let sf = telescoped_sf(&v, &v, &[false; 3], gamma, 2);
        assert!(sf.iter().all(|&x| (x - 100.0).abs() < 1e-3), "{sf:?}");
    }

    #[test]
    fn ema_is_debiased() {
        let mut e = Ema::new(0.98, 2);
        assert_eq!(e.value(), vec![0.0, 0.0]);
        e.update(&[3.0, -1.0]);
        let v = e.value();
        assert!((v[0] - 3.0).abs() < 1e-12 && (v[1] + 1.0).abs() < 1e-12);
        e.update(&[3.0, -1.0]);
        assert!((e.value()[0] - 3.0).abs() < 1e-12);
    }

    #[test]
    fn upstream_is_the_gradient_of_the_gap_objective() {
        // L(ψ̂) with ψ̂ = mean_B ψ_i / (1−γ) (next term fixed): dL/dψ_ij = −(1−γ) w_j / B
        let (gamma, b, d) = (0.9f32, 3, 2);
        let w = vec![0.7, -1.3];
        let expert = vec![2.0, 1.0];
        let psi: Vec<f64> = vec![0.3, 0.1, -0.2, 0.5, 0.9, -0.4];
        let objective = |p: &[f64]| {
            let learner: Vec<f64> = (0..d)
                .map(|j| {
                    (0..b).map(|i| p[i * d + j]).sum::<f64>() / (b as f64 * (1.0 - gamma as f64))
                })
                .collect();
            gap_objective(&w, &expert, &learner, gamma)
        };
        let up = actor_upstream(&w, 1, b, gamma, d);
        for k in 0..psi.len() {
            let (mut hi, mut lo) = (psi.clone(), psi.clone());
            hi[k] += 1e-4;
            lo[k] -= 1e-4;
            let fd = (objective(&hi) - objective(&lo)) / 2e-4;
            assert!((fd - up[k] as f64).abs() < 1e-5, "{k}: {fd} vs {}", up[k]);
        }
    }

    #[test]
    fn implied_reward_is_the_direction_dot_the_features() {
        assert_eq!(
            implied_reward(&[1.0, -2.0], &[1.0, 1.0, 0.5, 0.0], 2),
            vec![-1.0, 0.5]
        );
    }
}
