//! The `Backend` trait: every kernel of the engine, with forward and backward, batched over M.
//!
//! Buffers live on the backend (`Buf` for f32, `Idx` for u32). Inputs are taken by `&`,
//! outputs by `&mut`, so Rust's borrow rules guarantee that a kernel never reads and writes the
//! same buffer. On the GPU backend a call records a dispatch; recorded work is submitted by
//! `read` (which then waits), `write` (so earlier work sees the old contents) and `sync`;
//! [`Backend::transfers`] counts those round trips.

use super::error::Result;
use super::shapes::{
    Act, AdamStep, CrossSpec, GatherDims, LinearDims, PairwiseSpec, ParamAt, PolicyDims, PolicyDraw,
};

/// A compute backend: the CPU reference or wgpu.
pub trait Backend {
    /// A device buffer of f32.
    type Buf;
    /// A device buffer of u32 (factor ids, group ids).
    type Idx;

    /// Human-readable name, e.g. `cpu (2 threads)` or `wgpu Vulkan: llvmpipe`.
    fn name(&self) -> String;

    fn upload(&self, data: &[f32]) -> Result<Self::Buf>;
    fn upload_u32(&self, data: &[u32]) -> Result<Self::Idx>;
    fn zeros(&self, len: usize) -> Result<Self::Buf>;
    /// Overwrites `buf` with `data` (same length).
    fn write(&self, buf: &mut Self::Buf, data: &[f32]) -> Result<()>;
    /// Copies a buffer back to the host, waiting (with a timeout) for pending work.
    fn read(&self, buf: &Self::Buf) -> Result<Vec<f32>>;
    fn len(&self, buf: &Self::Buf) -> usize;
    fn idx_len(&self, idx: &Self::Idx) -> usize;
    /// Submits recorded work and waits for it (with a timeout). No-op on the CPU.
    fn sync(&self) -> Result<()>;
    /// Submits recorded work without waiting for it (the host goes on preparing the next
    /// step while the device runs this one). No-op on the CPU.
    fn flush(&self) -> Result<()> {
        self.sync()
    }
    /// Whether buffers live in host memory, so that a `read` is a copy rather than a device
    /// round trip (the CPU backend). Code with a host form that must stay bit for bit what
    /// it was (SAC's f64 entropy-coefficient step) takes it here.
    fn host_resident(&self) -> bool {
        false
    }
    /// Host↔device traffic so far (zeros on the CPU, which moves nothing).
    fn transfers(&self) -> super::Transfers {
        super::Transfers::default()
    }
    /// `dst[dst_at..dst_at+len] = src[src_at..src_at+len]`.
    fn copy(
        &self,
        src: &Self::Buf,
        src_at: usize,
        dst: &mut Self::Buf,
        dst_at: usize,
        len: usize,
    ) -> Result<()>;
    /// `buf[..] = 0`.
    fn fill_zero(&self, buf: &mut Self::Buf) -> Result<()>;

    /// `y = act(x W^T + b)` per model. `x: (M, B, in)`, params at `at`, `y: (M, B, out)`.
    fn linear_forward(
        &self,
        d: LinearDims,
        act: Act,
        x: &Self::Buf,
        params: &Self::Buf,
        at: ParamAt,
        y: &mut Self::Buf,
    ) -> Result<()>;

    /// Every layer of an MLP's forward: layer `l` of `layers` reads `acts[l − 1]` (`x` for the
    /// first) and writes `acts[l]`. By default [`Backend::linear_forward`] layer by layer; a
    /// backend may run a model's whole stack at once (the CPU: one task per model).
    fn mlp_forward(
        &self,
        layers: &[(LinearDims, ParamAt, Act)],
        params: &Self::Buf,
        x: &Self::Buf,
        acts: &mut [Self::Buf],
    ) -> Result<()> {
        for (l, &(d, at, act)) in layers.iter().enumerate() {
            let (done, rest) = acts.split_at_mut(l);
            let input = if l == 0 { x } else { &done[l - 1] };
            self.linear_forward(d, act, input, params, at, &mut rest[0])?;
        }
        Ok(())
    }

    /// Backward of [`Backend::linear_forward`]. `dy: (M, B, out)` holds dL/dy on entry and is
    /// overwritten with dL/dz (`z` the pre-activation); `y` is the forward output. Writes
    /// (replaces) dL/dW, dL/db into `grads` at the same offsets `at` when given (`None` skips
    /// the weight gradients, e.g. backpropagating through a critic into the actor), and dL/dx
    /// `(M, B, in)` into `dx` when given.
    #[allow(clippy::too_many_arguments)]
    fn linear_backward(
        &self,
        d: LinearDims,
        act: Act,
        x: &Self::Buf,
        params: &Self::Buf,
        at: ParamAt,
        y: &Self::Buf,
        dy: &mut Self::Buf,
        grads: Option<&mut Self::Buf>,
        dx: Option<&mut Self::Buf>,
    ) -> Result<()>;

    /// Gathered linear layer (context-modulated input layer, Sec. 4.1):
    /// `y[n] = act(W[g(n)] x[n] + b[g(n)])`. `x: (N, in)`, `groups: (N,)`,
    /// `table: (G, out*in + out)`, `y: (N, out)`.
    fn gather_linear_forward(
        &self,
        d: GatherDims,
        act: Act,
        x: &Self::Buf,
        groups: &Self::Idx,
        table: &Self::Buf,
        y: &mut Self::Buf,
    ) -> Result<()>;

    /// Backward of the gathered layer: `dy: (N, out)` is overwritten with dL/dz; writes
    /// `dtable: (G, out*in + out)` (the per-sample gradients scatter-added per group) and
    /// `dx: (N, in)` when given.
    #[allow(clippy::too_many_arguments)]
    fn gather_linear_backward(
        &self,
        d: GatherDims,
        act: Act,
        x: &Self::Buf,
        groups: &Self::Idx,
        table: &Self::Buf,
        y: &Self::Buf,
        dy: &mut Self::Buf,
        dtable: &mut Self::Buf,
        dx: Option<&mut Self::Buf>,
    ) -> Result<()>;

    /// Row-wise L2 normalisation `u = z / max(‖z‖, 1e-12)`. `z, u: (rows, dim)`, `norms: (rows,)`.
    fn l2_normalize(
        &self,
        rows: usize,
        dim: usize,
        z: &Self::Buf,
        u: &mut Self::Buf,
        norms: &mut Self::Buf,
    ) -> Result<()>;

    /// Backward of [`Backend::l2_normalize`]: `dz = (du − u (u·du)) / ‖z‖`.
    fn l2_normalize_backward(
        &self,
        rows: usize,
        dim: usize,
        u: &Self::Buf,
        norms: &Self::Buf,
        du: &Self::Buf,
        dz: &mut Self::Buf,
    ) -> Result<()>;

    /// Row-wise cosine similarity of unit vectors, `sim[i] = u_a[i] · u_b[i]`. `(rows, dim)` → `(rows,)`.
    fn rowwise_dot(
        &self,
        rows: usize,
        dim: usize,
        a: &Self::Buf,
        b: &Self::Buf,
        out: &mut Self::Buf,
    ) -> Result<()>;

    /// Backward of [`Backend::rowwise_dot`]: from `dout: (rows,)` writes `da = dout · b` and
    /// `db = dout · a`, both `(rows, dim)` (e.g. through the reward's similarities, Eq. 3, into
    /// the calibration loss, Eq. 9).
    #[allow(clippy::too_many_arguments)]
    fn rowwise_dot_backward(
        &self,
        rows: usize,
        dim: usize,
        a: &Self::Buf,
        b: &Self::Buf,
        dout: &Self::Buf,
        da: &mut Self::Buf,
        db: &mut Self::Buf,
    ) -> Result<()>;

    /// Fused pairwise margin loss over all pairs of one batch (Eq. 7 per pair, mean over the
    /// `N(N−1)/2` pairs as in Eq. 8), on **unit** vectors `u: (N, d)` (see
    /// [`Backend::l2_normalize`]), so `sim = u_i · u_j` (Eq. 6). `factor: (N,)`, `phase: (N,)`.
    /// Writes `du: (N, d)` = dL/du and `loss[loss_at]` = mean loss. Never materialises N×N.
    ///
    /// The normalisation is a separate kernel with its own backward, so the full pipeline
    /// on raw encoder outputs `z` is: `l2_normalize(z) → u`, `pairwise_margin(u) → dL/du`,
    /// `l2_normalize_backward(u, ‖z‖, dL/du) → dL/dz`. Labels and margins: [`PairwiseSpec`].
    #[allow(clippy::too_many_arguments)]
    fn pairwise_margin(
        &self,
        spec: &PairwiseSpec,
        u: &Self::Buf,
        factor: &Self::Idx,
        phase: &Self::Buf,
        du: &mut Self::Buf,
        loss: &mut Self::Buf,
        loss_at: usize,
    ) -> Result<()>;

    /// Cross form over `A × B`: every pair negative, `max(0, u_a·u_b − margin)`, mean over
    /// `|A|·|B|` pairs. `ua: (na, d)`, `ub: (nb, d)`; writes `dua`, `dub` and `loss[loss_at]`.
    #[allow(clippy::too_many_arguments)]
    fn cross_margin(
        &self,
        spec: &CrossSpec,
        ua: &Self::Buf,
        ub: &Self::Buf,
        dua: &mut Self::Buf,
        dub: &mut Self::Buf,
        loss: &mut Self::Buf,
        loss_at: usize,
    ) -> Result<()>;

    /// Row-wise concatenation `out = [a | b]`: `a: (rows, da)`, `b: (rows, db)`,
    /// `out: (rows, da + db)` (e.g. a critic's input `[obs | act]`).
    #[allow(clippy::too_many_arguments)]
    fn concat_cols(
        &self,
        rows: usize,
        da: usize,
        db: usize,
        a: &Self::Buf,
        b: &Self::Buf,
        out: &mut Self::Buf,
    ) -> Result<()>;

    /// Backward of [`Backend::concat_cols`]: splits `dout: (rows, da + db)` into
    /// `grad_a: (rows, da)` and `grad_b: (rows, db)`.
    #[allow(clippy::too_many_arguments)]
    fn split_cols(
        &self,
        rows: usize,
        da: usize,
        db: usize,
        dout: &Self::Buf,
        grad_a: &mut Self::Buf,
        grad_b: &mut Self::Buf,
    ) -> Result<()>;

    /// Mean squared error per model: buffers hold `models` blocks of `n` elements `(M, n)`;
    /// `loss[loss_at + m] = mean_i (pred − target)²` of block `m` and `dpred = 2 (pred − target)/n`
    /// (each model's own mean, as if it were trained alone).
    #[allow(clippy::too_many_arguments)]
    fn mse(
        &self,
        models: usize,
        n: usize,
        pred: &Self::Buf,
        target: &Self::Buf,
        dpred: &mut Self::Buf,
        loss: &mut Self::Buf,
        loss_at: usize,
    ) -> Result<()>;

    /// Binary cross-entropy on logits per model, mean over each block of `n`:
    /// `softplus(x) − y x` (stable form), `labels` in [0, 1]. Writes `dlogits = (σ(x) − y)/n`
    /// and `loss[loss_at + m]`.
    #[allow(clippy::too_many_arguments)]
    fn bce_logits(
        &self,
        models: usize,
        n: usize,
        logits: &Self::Buf,
        labels: &Self::Buf,
        dlogits: &mut Self::Buf,
        loss: &mut Self::Buf,
        loss_at: usize,
    ) -> Result<()>;

    /// Mean of each block of `n` elements of `x: (M, n)` into `out[out_at + m]`.
    fn mean(
        &self,
        models: usize,
        n: usize,
        x: &Self::Buf,
        out: &mut Self::Buf,
        out_at: usize,
    ) -> Result<()>;

    /// One AdamW step over a whole flat parameter buffer (one dispatch). `params, grads, m, v`
    /// have equal lengths.
    fn adam(
        &self,
        step: &AdamStep,
        params: &mut Self::Buf,
        grads: &Self::Buf,
        m: &mut Self::Buf,
        v: &mut Self::Buf,
    ) -> Result<()>;

    /// Polyak averaging of a target network: `target ← (1 − tau) target + tau source`.
    fn polyak(&self, tau: f32, source: &Self::Buf, target: &mut Self::Buf) -> Result<()>;

    /// `y[..n] += alpha · x[..n]` (sums of gradients, scaled copies after a `fill_zero`).
    fn axpy(&self, n: usize, alpha: f32, x: &Self::Buf, y: &mut Self::Buf) -> Result<()>;

    /// Tanh-squashed Gaussian policy head (SB3 `SquashedDiagGaussianDistribution`):
    /// `log_std = clamp(head_std, −20, 2)`, `u = mean + exp(log_std) ε`, `a = tanh(u)`,
    /// `log π = Σ_k [−ε_k²/2 − log_std_k − ln(2π)/2 − ln(1 − a_k² + 1e−6)]`.
    /// `head: (M, B, 2A)`, writes `actions, noise: (M, B, A)` and `log_prob: (M, B)`.
    /// Model m draws `ε[m, b, k] = normal(seeds[m], counter, b·A + k)` (`seeds: (M,)`), so
    /// an agent's draws do not depend on M or on its position.
    #[allow(clippy::too_many_arguments)]
    fn policy_sample(
        &self,
        d: PolicyDims,
        draw: PolicyDraw,
        seeds: &Self::Idx,
        head: &Self::Buf,
        actions: &mut Self::Buf,
        noise: &mut Self::Buf,
        log_prob: &mut Self::Buf,
    ) -> Result<()>;

    /// Backward of [`Backend::policy_sample`] (reparameterised): given dL/da `(M, B, A)` and
    /// dL/dlogπ `(M, B)`, writes dL/dhead `(M, B, 2A)`.
    #[allow(clippy::too_many_arguments)]
    fn policy_backward(
        &self,
        d: PolicyDims,
        head: &Self::Buf,
        actions: &Self::Buf,
        noise: &Self::Buf,
        dactions: &Self::Buf,
        dlog_prob: &Self::Buf,
        dhead: &mut Self::Buf,
    ) -> Result<()>;

    // ---- The baselines' elementwise pieces (`docs/methods.md`), between their GEMMs. ----

    /// Reparameterised sample and KL of a diagonal Gaussian (TraIRL's VAE, `docs/methods.md`): `lv = clamp(log σ², ±LOG_VAR_CLAMP)`, `z = μ + e^{lv/2} ⊙ ε` and per row
    /// `kl = ½ Σ_j (μ_j² + e^{lv_j} − lv_j − 1)`. `mu, log_var, eps, z: (rows, dim)`,
    /// `kl: (rows,)` (see [`crate::engine::shapes::LOG_VAR_CLAMP`]).
    #[allow(clippy::too_many_arguments)]
    fn vae_sample_kl(
        &self,
        rows: usize,
        dim: usize,
        mu: &Self::Buf,
        log_var: &Self::Buf,
        eps: &Self::Buf,
        z: &mut Self::Buf,
        kl: &mut Self::Buf,
    ) -> Result<()>;

    /// Backward of [`Backend::vae_sample_kl`] for `L = Σ dz ⊙ z + w_kl Σ_rows kl`:
    /// `dμ = dz + w_kl μ`, `dlog σ² = [dz ⊙ ½ σ ⊙ ε + w_kl ½ (e^{lv} − 1)] ⊙ 1(|log σ²| < clamp)`
    /// (the clamp's gradient mask). All `(rows, dim)`.
    #[allow(clippy::too_many_arguments)]
    fn vae_sample_kl_backward(
        &self,
        rows: usize,
        dim: usize,
        w_kl: f32,
        mu: &Self::Buf,
        log_var: &Self::Buf,
        eps: &Self::Buf,
        dz: &Self::Buf,
        dmu: &mut Self::Buf,
        dlog_var: &mut Self::Buf,
    ) -> Result<()>;

    /// `x ← clamp(x, ±bound)` in place, `mask = 1(|x| < bound)` of the input: the gradient
    /// mask of the clamp (TraIRL's reward clamp ±10, `docs/methods.md`). `x, mask: (n,)`.
    fn clamp_with_mask(
        &self,
        n: usize,
        bound: f32,
        x: &mut Self::Buf,
        mask: &mut Self::Buf,
    ) -> Result<()>;

    /// `s = 1 − h²`: the slope of a tanh from its output (the gradient penalty's input
    /// gradient, `docs/methods.md`). `h, s: (n,)`.
    fn tanh_slope(&self, n: usize, h: &Self::Buf, s: &mut Self::Buf) -> Result<()>;

    /// Backward of [`Backend::tanh_slope`] through `h = tanh(a)` to the pre-activation:
    /// `ā = −2 h ⊙ s̄ ⊙ (1 − h²)` (`docs/methods.md`). `h, s_bar, a_bar: (n,)`.
    fn tanh_slope_backward(
        &self,
        n: usize,
        h: &Self::Buf,
        s_bar: &Self::Buf,
        a_bar: &mut Self::Buf,
    ) -> Result<()>;

    /// `out = a ⊙ b`, all `(n,)`.
    fn mul(&self, n: usize, a: &Self::Buf, b: &Self::Buf, out: &mut Self::Buf) -> Result<()>;

    /// `y += (α a) ⊙ b`, all `(n,)` (α = −2: `h̄ −= 2 h ⊙ s̄`, the backward of
    /// [`Backend::tanh_slope`] into `h` where `h` has a second use).
    fn add_mul(
        &self,
        n: usize,
        alpha: f32,
        a: &Self::Buf,
        b: &Self::Buf,
        y: &mut Self::Buf,
    ) -> Result<()>;

    /// `x ← α x`, `(n,)`.
    fn scale(&self, n: usize, alpha: f32, x: &mut Self::Buf) -> Result<()>;

    /// The WGAN-GP penalty's outer piece on input gradients `g: (rows, dim)` (`docs/methods.md`): `loss[loss_at] = P = 1/rows Σ_i (‖g_i‖ − 1)²` and
    /// `gbar = weight · ∂P/∂g = weight · 2 (‖g_i‖ − 1) g_i / (‖g_i‖ rows)` `(rows, dim)`
    /// (0 for a row with `g_i = 0`).
    #[allow(clippy::too_many_arguments)]
    fn penalty_outer(
        &self,
        rows: usize,
        dim: usize,
        weight: f32,
        g: &Self::Buf,
        gbar: &mut Self::Buf,
        loss: &mut Self::Buf,
        loss_at: usize,
    ) -> Result<()>;

    /// Row interpolation `out_i = α_i a_i + (1 − α_i) b_i` (the penalty's points
    /// ẑ = α z̄_E + (1 − α) z̄_L, `docs/methods.md`). `alpha: (rows,)`, `a, b, out: (rows, dim)`.
    #[allow(clippy::too_many_arguments)]
    fn lerp_rows(
        &self,
        rows: usize,
        dim: usize,
        alpha: &Self::Buf,
        a: &Self::Buf,
        b: &Self::Buf,
        out: &mut Self::Buf,
    ) -> Result<()>;

    /// TD3's target-policy smoothing (SFM, `docs/methods.md`):
    /// `out = clip(a + clip(σ n, −clip, clip), −1, 1)` with given draws `n ~ N(0, 1)`.
    /// `actions, noise, out: (n,)`.
    #[allow(clippy::too_many_arguments)]
    fn smooth_target_actions(
        &self,
        n: usize,
        sigma: f32,
        clip: f32,
        actions: &Self::Buf,
        noise: &Self::Buf,
        out: &mut Self::Buf,
    ) -> Result<()>;

    /// SFM's vector TD target with the **mean** of the twin targets (`docs/methods.md`):
    /// `y = φ + γ_i · ½ (ψ̄₁ + ψ̄₂)`, `γ_i = γ (1 − term_i)` given per row.
    /// `phi, next1, next2, y: (rows, dim)`, `discount: (rows,)`.
    #[allow(clippy::too_many_arguments)]
    fn sf_td_target(
        &self,
        rows: usize,
        dim: usize,
        phi: &Self::Buf,
        next1: &Self::Buf,
        next2: &Self::Buf,
        discount: &Self::Buf,
        y: &mut Self::Buf,
    ) -> Result<()>;

    // ---- SAC's per-update pieces (`algo::sac::update`), so that an update stays on the
    // device. `d.models` = M agents, `d.batch` = B; twin critics `(2M, B)`. ----

    /// `out = exp(x)`, `(n,)` (α from log α).
    fn exp(&self, n: usize, x: &Self::Buf, out: &mut Self::Buf) -> Result<()>;

    /// Soft TD target `y = r + γ (1 − d) (min_j Q'_j(s', a') − α log π(a'|s'))`, `(M, B)`,
    /// from `q_next (2M, B)`, `logp_next (M, B)`, `alpha (M,)`, `rewards (M, B)` and
    /// `not_done = 1 − terminated (M, B)`.
    #[allow(clippy::too_many_arguments)]
    fn sac_td_target(
        &self,
        d: PolicyDims,
        gamma: f32,
        q_next: &Self::Buf,
        logp_next: &Self::Buf,
        alpha: &Self::Buf,
        rewards: &Self::Buf,
        not_done: &Self::Buf,
        y: &mut Self::Buf,
    ) -> Result<()>;

    /// Gradient of the critics' loss `½ Σ_j mean_b (Q_j − y)²`: `dq = (Q_j − y)/B (2M, B)`;
    /// per agent the loss `critic_loss (M,)` and `q_mean = mean_b Q_0 (M,)`.
    #[allow(clippy::too_many_arguments)]
    fn sac_critic_grad(
        &self,
        d: PolicyDims,
        q: &Self::Buf,
        y: &Self::Buf,
        dq: &mut Self::Buf,
        critic_loss: &mut Self::Buf,
        q_mean: &mut Self::Buf,
    ) -> Result<()>;

    /// The actor loss `mean_b (α log π − min_j Q_j)`'s gradient into the critics' outputs,
    /// `dq (2M, B)` (−1/B on the smaller critic, ties: Q_0), and into log π, `dlogp = α/B
    /// (M, B)`; per agent the loss `actor_loss (M,)`. `q_pi (2M, B)`, `logp_pi (M, B)`,
    /// `alpha (M,)`.
    #[allow(clippy::too_many_arguments)]
    fn sac_actor_grad(
        &self,
        d: PolicyDims,
        q_pi: &Self::Buf,
        logp_pi: &Self::Buf,
        alpha: &Self::Buf,
        dq: &mut Self::Buf,
        dlogp: &mut Self::Buf,
        actor_loss: &mut Self::Buf,
    ) -> Result<()>;

    /// One f32 Adam step (`step` 1-based) of every agent's log α on `J(α) = −log α
    /// (mean_b log π + H̄)`: `logp_pi (M, B)`, `log_alpha (M,)`, moments `adam (2M,)` = m | v,
    /// the loss (before the step) into `alpha_loss (M,)`.
    #[allow(clippy::too_many_arguments)]
    fn entropy_coef_step(
        &self,
        d: PolicyDims,
        step: u32,
        lr: f32,
        target_entropy: f32,
        logp_pi: &Self::Buf,
        log_alpha: &mut Self::Buf,
        adam: &mut Self::Buf,
        alpha_loss: &mut Self::Buf,
    ) -> Result<()>;

    /// `out[i] = x[i] + x[n + i]`: `x (2n,)`, `out (n,)` (the twin critics' dJ/da summed).
    fn add_halves(&self, n: usize, x: &Self::Buf, out: &mut Self::Buf) -> Result<()>;
}
