//! TraIRL's host-side reductions (`docs/methods.md`): the f-IRL covariance weights and
//! the global gradient-norm clip. The elementwise pieces between the GEMMs (the
//! reparameterised Gaussian with its KL, the reward clamp with its gradient mask, the
//! gradient penalty's tanh slope, products and outer piece) are [`crate::engine::Backend`]
//! kernels with a CPU reference and a WGSL version.
//!
//! These two stay on the host. Each reduces a whole batch to a few numbers the host needs
//! anyway: the covariance takes one critic value per state of ≈ 32 trajectories to N costs
//! C_n and uploads one weight per state (the host also assembles the trajectories); the clip
//! takes the squared norm of the reward's ≈ 2.5k gradients, compared with a threshold on the
//! host. On the device each would be a one-workgroup reduction followed by a read of its
//! result, the same read it replaces.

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
    fn grad_clip_scales_to_the_max_norm() {
        let mut g = [3.0, 4.0];
        assert_eq!(clip_grad_norm(&mut g, 1.0), 5.0);
        assert!((g[0] - 0.6).abs() < 1e-5 && (g[1] - 0.8).abs() < 1e-5);
        let mut g = [0.3, 0.4];
        clip_grad_norm(&mut g, 1.0);
        assert_eq!(g, [0.3, 0.4]);
    }
}
