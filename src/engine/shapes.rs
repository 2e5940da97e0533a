//! Shape and hyperparameter descriptors handed to the kernels, with their validation.

use super::error::{check_len, check_min_len, EngineError, Result};

/// Activation fused into a linear layer: `y = act(x W^T + b)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Act {
    Identity,
    Relu,
    Tanh,
}

impl Act {
    /// The code the WGSL kernels use (`0` identity, `1` relu, `2` tanh).
    pub fn code(self) -> u32 {
        match self {
            Act::Identity => 0,
            Act::Relu => 1,
            Act::Tanh => 2,
        }
    }

    /// `act(z)`.
    #[inline(always)]
    pub fn apply(self, z: f32) -> f32 {
        match self {
            Act::Identity => z,
            Act::Relu => z.max(0.0),
            Act::Tanh => super::tanh::tanh(z),
        }
    }

    /// `act'(z)` expressed through the output `y = act(z)` (so the pre-activation need not be kept).
    #[inline(always)]
    pub fn grad_from_output(self, y: f32) -> f32 {
        match self {
            Act::Identity => 1.0,
            Act::Relu => {
                if y > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            Act::Tanh => 1.0 - y * y,
        }
    }

    /// `y = act(y)` over a slice, the activation chosen once outside the loop (so that the
    /// loop vectorises; the same values as [`Act::apply`] element by element).
    pub fn apply_in_place(self, ys: &mut [f32]) {
        match self {
            Act::Identity => {}
            Act::Relu => ys.iter_mut().for_each(|v| *v = v.max(0.0)),
            Act::Tanh => super::tanh::tanh_in_place(ys),
        }
    }

    /// `y = act(y + bias)` row by row, `ys: (rows, out)`, `bias: (out,)`: the bias and the
    /// activation in one pass over a layer's GEMM output (the same bits as filling the rows
    /// with the bias and accumulating the product onto them: one addition, either order).
    pub fn add_bias_apply(self, ys: &mut [f32], bias: &[f32]) {
        let rows = ys.chunks_exact_mut(bias.len());
        match self {
            Act::Identity => rows.for_each(|r| r.iter_mut().zip(bias).for_each(|(v, b)| *v += b)),
            Act::Relu => rows.for_each(|r| {
                r.iter_mut()
                    .zip(bias)
                    .for_each(|(v, b)| *v = (*v + b).max(0.0))
            }),
            Act::Tanh => rows.for_each(|r| {
                r.iter_mut()
                    .zip(bias)
                    .for_each(|(v, b)| *v = super::tanh::tanh(*v + b))
            }),
        }
    }

    /// `g *= act'(y)` over slices (see [`Act::grad_from_output`]), the activation chosen
    /// once outside the loop.
    pub fn scale_by_grad(self, g: &mut [f32], y: &[f32]) {
        debug_assert_eq!(g.len(), y.len());
        match self {
            Act::Identity => {}
            Act::Relu => g
                .iter_mut()
                .zip(y)
                .for_each(|(g, &y)| *g *= Act::Relu.grad_from_output(y)),
            Act::Tanh => g.iter_mut().zip(y).for_each(|(g, &y)| *g *= 1.0 - y * y),
        }
    }
}

/// A linear layer batched over `models` independent networks.
/// `x: (M, B, in)`, `w: (M, out, in)`, `b: (M, out)`, `y: (M, B, out)`, all row-major.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinearDims {
    pub models: usize,
    pub batch: usize,
    pub inp: usize,
    pub out: usize,
}

impl LinearDims {
    pub fn x_len(&self) -> usize {
        self.models * self.batch * self.inp
    }
    pub fn y_len(&self) -> usize {
        self.models * self.batch * self.out
    }
    pub fn w_len(&self) -> usize {
        self.models * self.out * self.inp
    }
    pub fn b_len(&self) -> usize {
        self.models * self.out
    }
    /// Multiply-adds of the forward pass, times two (flops).
    pub fn forward_flops(&self) -> f64 {
        2.0 * (self.models * self.batch * self.inp * self.out) as f64
    }
    pub fn describe(&self) -> String {
        format!(
            "(M={}, B={}, in={}, out={})",
            self.models, self.batch, self.inp, self.out
        )
    }
}

/// Where one linear layer's parameters sit in a flat parameter buffer (element offsets):
/// `w` at `w..w + M*out*in` as `(M, out, in)`, `b` at `b..b + M*out` as `(M, out)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamAt {
    pub w: usize,
    pub b: usize,
}

impl ParamAt {
    /// Checks that a parameter buffer of `len` elements holds this layer.
    pub fn check(
        &self,
        kernel: &'static str,
        what: &'static str,
        len: usize,
        d: &LinearDims,
    ) -> Result<()> {
        check_min_len(kernel, what, len, self.w + d.w_len(), || {
            format!("weights at {} of {}", self.w, d.describe())
        })?;
        check_min_len(kernel, what, len, self.b + d.b_len(), || {
            format!("bias at {} of {}", self.b, d.describe())
        })
    }
}

/// The per-sample gathered linear layer of the context-modulated input layer (Sec. 4.1):
/// `y[n] = act(W[g(n)] x[n] + b[g(n)])` with `x: (N, in)`, group ids `g: (N,)` in `0..groups`,
/// a parameter table `(groups, out*in + out)` (row `v` = `W(c_v)` row-major `(out, in)` then
/// `b(c_v)` `(out,)`), and `y: (N, out)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GatherDims {
    pub groups: usize,
    pub batch: usize,
    pub inp: usize,
    pub out: usize,
}

impl GatherDims {
    /// Length of one row of the parameter table: `out*in + out`.
    pub fn row_len(&self) -> usize {
        self.out * self.inp + self.out
    }
    pub fn describe(&self) -> String {
        format!(
            "(groups={}, N={}, in={}, out={})",
            self.groups, self.batch, self.inp, self.out
        )
    }
}

/// The fused pairwise margin loss over all `n(n-1)/2` pairs of one batch (Eq. 7, 8).
///
/// Labels come from `(factor id, phase ψ)`: a pair is positive when the factors match and
/// `|Δψ| < delta`; otherwise negative with margin `ε = diff_margin` if the factors differ and
/// `ε(Δψ) = hi − (hi − lo)·clamp((|Δψ| − δ)/(1 − δ), 0, 1)` if they match (see
/// [`PairwiseSpec::margin`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairwiseSpec {
    /// Number of samples N.
    pub n: usize,
    /// Latent dimension d (1..=8).
    pub dim: usize,
    /// Phase tolerance δ (paper: 0.05).
    pub delta: f32,
    /// Margin when the factors differ (paper: "diff margin", 0.1).
    pub diff_margin: f32,
    /// Lower end of the temporal alignment margin range (paper: 0.5).
    pub margin_lo: f32,
    /// Upper end of the temporal alignment margin range (paper: 1.0).
    pub margin_hi: f32,
}

/// Largest latent dimension the pairwise kernels support.
pub const MAX_PAIR_DIM: usize = 8;

impl PairwiseSpec {
    /// The paper's dynamics-space settings (Table of the appendix) for `n` samples of dim `dim`.
    pub fn paper(n: usize, dim: usize) -> Self {
        PairwiseSpec {
            n,
            dim,
            delta: 0.05,
            diff_margin: 0.1,
            margin_lo: 0.5,
            margin_hi: 1.0,
        }
    }

    /// Number of pairs `n(n-1)/2`.
    pub fn pairs(&self) -> usize {
        self.n * self.n.saturating_sub(1) / 2
    }

    /// Margin ε of a negative pair that shares its factor, as a function of `|Δψ| >= δ`:
    /// `hi` right past the tolerance, falling linearly to `lo` at `|Δψ| = 1`.
    #[inline(always)]
    pub fn margin(&self, abs_dpsi: f32) -> f32 {
        let t = ((abs_dpsi - self.delta) / (1.0 - self.delta)).clamp(0.0, 1.0);
        self.margin_hi - (self.margin_hi - self.margin_lo) * t
    }

    /// Loss `l` of one pair and `dl/dsim`, from its cosine similarity and labels.
    #[inline(always)]
    pub fn pair_loss(&self, sim: f32, same: bool, abs_dpsi: f32) -> (f32, f32) {
        if same && abs_dpsi < self.delta {
            (1.0 - sim, -1.0)
        } else {
            let eps = if same {
                self.margin(abs_dpsi)
            } else {
                self.diff_margin
            };
            if sim > eps {
                (sim - eps, 1.0)
            } else {
                (0.0, 0.0)
            }
        }
    }

    pub fn validate(&self, kernel: &'static str) -> Result<()> {
        if self.dim == 0 || self.dim > MAX_PAIR_DIM {
            return Err(EngineError::Invalid {
                kernel,
                message: format!("latent dim {} not in 1..={MAX_PAIR_DIM}", self.dim),
            });
        }
        if self.n < 2 {
            return Err(EngineError::Invalid {
                kernel,
                message: format!("need at least 2 samples for pairs, got {}", self.n),
            });
        }
        if !(self.delta > 0.0 && self.delta < 1.0) {
            return Err(EngineError::Invalid {
                kernel,
                message: format!("phase tolerance δ = {} not in (0, 1)", self.delta),
            });
        }
        Ok(())
    }
}

/// The cross form of the margin loss over all `na·nb` pairs of two sets (expert `A` vs
/// learner `B`): every pair is a negative, `l = max(0, sim(a_i, b_j) − margin)`, mean over pairs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrossSpec {
    pub na: usize,
    pub nb: usize,
    pub dim: usize,
    /// Paper: "expert-learner margin", 0.5.
    pub margin: f32,
}

impl CrossSpec {
    pub fn pairs(&self) -> usize {
        self.na * self.nb
    }
    pub fn validate(&self, kernel: &'static str) -> Result<()> {
        if self.dim == 0 || self.dim > MAX_PAIR_DIM {
            return Err(EngineError::Invalid {
                kernel,
                message: format!("latent dim {} not in 1..={MAX_PAIR_DIM}", self.dim),
            });
        }
        if self.na == 0 || self.nb == 0 {
            return Err(EngineError::Invalid {
                kernel,
                message: format!("empty set: |A| = {}, |B| = {}", self.na, self.nb),
            });
        }
        Ok(())
    }
}

/// One Adam step with decoupled weight decay (AdamW, Loshchilov & Hutter):
/// `p ← p − lr·wd·p; m ← β1 m + (1−β1) g; v ← β2 v + (1−β2) g²;`
/// `p ← p − lr · (m / (1−β1^t)) / (sqrt(v / (1−β2^t)) + eps)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamStep {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
    /// Step number, starting at 1.
    pub t: u32,
}

impl AdamStep {
    /// Bias corrections `(1 − β1^t, 1 − β2^t)`, computed in f64 on the host.
    pub fn corrections(&self) -> (f32, f32) {
        let t = self.t.max(1) as i32;
        (
            (1.0 - (self.beta1 as f64).powi(t)) as f32,
            (1.0 - (self.beta2 as f64).powi(t)) as f32,
        )
    }
}

/// Shapes of the tanh-squashed Gaussian policy head, batched over models:
/// `head: (M, B, 2A)` = `[mean (A) | log_std (A)]` per row, `actions: (M, B, A)`,
/// `noise: (M, B, A)`, `log_prob: (M, B)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PolicyDims {
    pub models: usize,
    pub batch: usize,
    pub act_dim: usize,
}

impl PolicyDims {
    pub fn rows(&self) -> usize {
        self.models * self.batch
    }
    pub fn describe(&self) -> String {
        format!("(M={}, B={}, A={})", self.models, self.batch, self.act_dim)
    }
}

/// Which noise the policy head draws: element `(m, b, k)` of the `(M, B, A)` noise tensor is
/// `normal(seeds[m], counter, b·A + k)` (see [`crate::engine::rng`]; the per-model seeds are
/// a buffer of the call); `deterministic` uses zero noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PolicyDraw {
    pub counter: u32,
    pub deterministic: bool,
}

/// SB3's clamp range of the policy's log standard deviation.
pub const LOG_STD_MIN: f32 = -20.0;
pub const LOG_STD_MAX: f32 = 2.0;
/// SB3's `TanhBijector` epsilon in `log(1 − tanh(u)² + eps)`.
pub const TANH_EPS: f32 = 1e-6;
/// The clamp of TraIRL's log σ² before `exp` in [`crate::engine::Backend::vae_sample_kl`]
/// (`docs/methods.md`): `lv = clamp(log σ², ±LOG_VAR_CLAMP)`.
pub const LOG_VAR_CLAMP: f32 = 10.0;

pub(crate) fn check_linear_io(
    kernel: &'static str,
    d: &LinearDims,
    x: usize,
    y: usize,
) -> Result<()> {
    check_len(kernel, "x", x, d.x_len(), || {
        format!("(M, B, in) = {}", d.describe())
    })?;
    check_len(kernel, "y", y, d.y_len(), || {
        format!("(M, B, out) = {}", d.describe())
    })
}
