//! CPU reference of SAC's per-update pieces between its GEMMs (`algo::sac::update`): the soft
//! TD target, the critics' and the actor's loss gradients with their per-agent losses, the
//! entropy coefficient's Adam step, and the sum of the twin critics' action gradients.
//!
//! These are the host loops the update ran before it was device-resident (the same f32
//! operations in the same order, so the CPU backend's SAC is bit for bit what it was); the
//! WGSL versions in `shaders/sac.wgsl` follow them, one thread per element or per agent.
//! Shapes: `M` agents, `B` transitions each; the twin critics are `(2M, B)` (critic 0 of every
//! agent, then critic 1); per-agent values are `(M,)`.

/// `y = r + γ (1 − d) (min_j Q'_j − α log π')`, `(M, B)`; `not_done = 1 − terminated`.
#[allow(clippy::too_many_arguments)]
pub fn td_target(
    batch: usize,
    gamma: f32,
    q_next: &[f32],
    logp_next: &[f32],
    alpha: &[f32],
    rewards: &[f32],
    not_done: &[f32],
    y: &mut [f32],
) {
    let n = y.len();
    for (i, y) in y.iter_mut().enumerate() {
        let min_q = q_next[i].min(q_next[n + i]);
        let soft = min_q - alpha[i / batch] * logp_next[i];
        *y = rewards[i] + not_done[i] * gamma * soft;
    }
}

/// The critics' gradient of `J(Q) = ½ Σ_j mean_b (Q_j − y)²`: `dq = (Q_j − y) / B`
/// `(2M, B)`, with per agent the loss (`critic_loss`) and `mean_b Q_0` (`q_mean`), summed
/// critic 0's rows then critic 1's, in order.
pub fn critic_grad(
    batch: usize,
    q: &[f32],
    y: &[f32],
    dq: &mut [f32],
    critic_loss: &mut [f32],
    q_mean: &mut [f32],
) {
    let n = y.len();
    let bs = batch as f32;
    critic_loss.fill(0.0);
    q_mean.fill(0.0);
    for j in 0..2 {
        for i in 0..n {
            let e = q[j * n + i] - y[i];
            dq[j * n + i] = e / bs;
            critic_loss[i / batch] += 0.5 * e * e / bs;
            if j == 0 {
                q_mean[i / batch] += q[i] / bs;
            }
        }
    }
}

/// The actor's gradient into the critics of `J(π) = mean_b (α log π − min_j Q_j)`:
/// `dq = −1/B` on the smaller critic of each row (ties: `Q_0`), 0 on the other `(2M, B)`;
/// `dlogp = α / B` `(M, B)`; per agent the loss `actor_loss` (summed in row order).
pub fn actor_grad(
    batch: usize,
    q_pi: &[f32],
    logp_pi: &[f32],
    alpha: &[f32],
    dq: &mut [f32],
    dlogp: &mut [f32],
    actor_loss: &mut [f32],
) {
    let n = logp_pi.len();
    let bs = batch as f32;
    actor_loss.fill(0.0);
    for i in 0..n {
        let (q0, q1) = (q_pi[i], q_pi[n + i]);
        let first = q0 <= q1;
        dq[i] = if first { -1.0 / bs } else { 0.0 };
        dq[n + i] = if first { 0.0 } else { -1.0 / bs };
        let a = alpha[i / batch];
        actor_loss[i / batch] += (a * logp_pi[i] - q0.min(q1)) / bs;
        dlogp[i] = a / bs;
    }
}

/// Adam's constants for log α (PyTorch `torch.optim.Adam` defaults).
pub const ALPHA_ADAM: (f32, f32, f32) = (0.9, 0.999, 1e-8);

/// One step of the entropy coefficient of every agent, in f32: `J(α) = −log α (mean_b log π +
/// H̄)`, so `g = −(mean log π + H̄)`; Adam at step `step` (1-based) on `log_alpha (M,)` with
/// moments `adam = [m (M,) | v (M,)]`; the loss (with the log α before the step) into
/// `alpha_loss (M,)`.
///
/// The GPU update runs this; the CPU update keeps its host step in f64 (`ScalarAdam`, bit for
/// bit the update's history), so this f32 form is the reference of the WGSL kernel.
#[allow(clippy::too_many_arguments)]
pub fn entropy_coef_step(
    batch: usize,
    step: u32,
    lr: f32,
    target_entropy: f32,
    logp_pi: &[f32],
    log_alpha: &mut [f32],
    adam: &mut [f32],
    alpha_loss: &mut [f32],
) {
    let (b1, b2, eps) = ALPHA_ADAM;
    let models = log_alpha.len();
    let c1 = 1.0 - b1.powi(step as i32);
    let c2 = 1.0 - b2.powi(step as i32);
    for m in 0..models {
        let mut sum = 0.0f32;
        for &lp in &logp_pi[m * batch..(m + 1) * batch] {
            sum += lp;
        }
        let mean_lp = sum / batch as f32;
        let g = -(mean_lp + target_entropy);
        alpha_loss[m] = -log_alpha[m] * (mean_lp + target_entropy);
        let (mo, vo) = (&mut adam[m], m + models);
        *mo = b1 * *mo + (1.0 - b1) * g;
        let mh = *mo / c1;
        adam[vo] = b2 * adam[vo] + (1.0 - b2) * g * g;
        let vh = adam[vo] / c2;
        log_alpha[m] -= lr * mh / (vh.sqrt() + eps);
    }
}

/// `out[i] = x[i] + x[n + i]`, `x: (2n,)` (the twin critics' action gradients summed).
pub fn add_halves(x: &[f32], out: &mut [f32]) {
    let n = out.len();
    for (i, o) in out.iter_mut().enumerate() {
        *o = x[i] + x[n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn td_target_bootstraps_unless_terminated() {
        // M = 2 agents, B = 2: q_next (2M, B) = critic 0 rows then critic 1 rows
        let q_next = [1.0, 5.0, 2.0, 2.0, 3.0, 4.0, 1.0, 9.0];
        let logp = [0.5, 0.5, -1.0, 0.0];
        let alpha = [0.1, 2.0];
        let mut y = [0.0; 4];
        td_target(
            2,
            0.9,
            &q_next,
            &logp,
            &alpha,
            &[1.0; 4],
            &[1.0, 0.0, 1.0, 1.0],
            &mut y,
        );
        assert!((y[0] - (1.0 + 0.9 * (1.0 - 0.05))).abs() < 1e-6); // min picks critic 0
        assert_eq!(y[1], 1.0); // terminated: reward only
        assert!((y[2] - (1.0 + 0.9 * (1.0 + 2.0))).abs() < 1e-6); // min picks critic 1
        assert!((y[3] - (1.0 + 0.9 * 2.0)).abs() < 1e-6);
    }

    #[test]
    fn actor_gradient_goes_to_the_smaller_critic() {
        // one agent, B = 3: Q_0 = [1, 3, 4], Q_1 = [2, 2.5, 4]
        let (mut dq, mut dlogp, mut loss) = ([9.0; 6], [0.0; 3], [0.0; 1]);
        let q = [1.0, 3.0, 4.0, 2.0, 2.5, 4.0];
        actor_grad(3, &q, &[0.5; 3], &[0.3], &mut dq, &mut dlogp, &mut loss);
        let t = -1.0 / 3.0;
        // row 0: Q_0 smaller; row 1: Q_1 smaller; row 2: a tie goes to Q_0
        assert_eq!(dq, [t, 0.0, t, 0.0, t, 0.0]);
        assert_eq!(dlogp, [0.1; 3]);
        let want = ((0.15 - 1.0) + (0.15 - 2.5) + (0.15 - 4.0)) / 3.0;
        assert!((loss[0] - want).abs() < 1e-6, "{loss:?}");
    }

    #[test]
    fn entropy_step_first_move_is_lr_against_the_gradient() {
        // mean log π = 1, H̄ = −3: g = 2 > 0, so log α falls by ≈ lr on Adam's first step
        let (mut la, mut adam, mut loss) = ([0.5f32], [0.0f32; 2], [0.0f32]);
        entropy_coef_step(2, 1, 1e-3, -3.0, &[0.5, 1.5], &mut la, &mut adam, &mut loss);
        assert!((la[0] - (0.5 - 1e-3)).abs() < 1e-6, "{la:?}");
        assert!((loss[0] + 0.5 * (1.0 - 3.0)).abs() < 1e-6);
    }
}
