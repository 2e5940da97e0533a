//! The WGAN-GP gradient penalty of TraIRL's critic with its exact double backprop, composed
//! of the backend's linear kernels and elementwise pieces and kept on the device.

use crate::engine::nn::MlpSpec;
use crate::engine::shapes::{Act, LinearDims, ParamAt};
use crate::engine::Backend;

/// The WGAN-GP penalty of a critic `z → [h1] tanh → [h2] tanh → 1` at `n` points, with the
/// buffers of its exact double backprop (`docs/methods.md`). Row vectors throughout:
///
/// ```text
/// h₁ = tanh(z W₁ᵀ + b₁), h₂ = tanh(h₁ W₂ᵀ + b₂), D = h₂ w₃ᵀ + b₃, sᵢ = 1 − hᵢ²
/// δ₂ = s₂ ⊙ w₃, u₁ = δ₂ W₂, δ₁ = s₁ ⊙ u₁, g = δ₁ W₁ = ∇_z D          (the input gradient)
/// P = 1/n Σ (‖g‖ − 1)²,  ḡ = ∂P/∂g
/// ∂W₁ += δ₁ᵀḡ;  δ̄₁ = ḡ W₁ᵀ;  ū₁ = s₁ ⊙ δ̄₁;  s̄₁ = u₁ ⊙ δ̄₁
/// ∂W₂ += δ₂ᵀū₁;  δ̄₂ = ū₁ W₂ᵀ;  ∂w₃ = Σ s₂ ⊙ δ̄₂;  s̄₂ = w₃ ⊙ δ̄₂
/// ā₂ = −2 h₂ ⊙ s̄₂ ⊙ s₂;  ∂W₂ += ā₂ᵀh₁, ∂b₂ = Σ ā₂;  h̄₁ = ā₂ W₂ − 2 h₁ ⊙ s̄₁
/// ā₁ = h̄₁ ⊙ s₁;  ∂W₁ += ā₁ᵀz, ∂b₁ = Σ ā₁                            (∂b₃ = 0)
/// ```
///
/// The products `x W` are `linear_backward`'s input gradient, `x Wᵀ` is `linear_forward` on a
/// copy of the parameters with zero biases, the outer-product sums are `linear_backward`'s
/// weight gradients (its bias part dropped where the formula has none; `∂w₃` is layer 3's
/// weight gradient with input `s₂ ⊙ δ̄₂` and `dD = 1`). The elementwise steps are the backend's
/// `tanh_slope`, `mul`, `tanh_slope_backward` (ā₂), `add_mul` (h̄₁ −= 2 h₁ ⊙ s̄₁) and
/// `penalty_outer` (P, ḡ); the parts of ∂params are summed on the device, each an `axpy` of
/// a zeroed buffer holding one layer's gradients, in the order of the formulas above. All of it
/// stays on the device; only P is read back.
pub struct GradPenalty<B: Backend> {
    pub n: usize,
    layers: Vec<(LinearDims, ParamAt, Act)>,
    ones: B::Buf,
    out: B::Buf,
    h1: B::Buf,
    h2: B::Buf,
    v2: B::Buf,
    delta2: B::Buf,
    u1: B::Buf,
    delta1: B::Buf,
    g: B::Buf,
    gbar: B::Buf,
    dbar1: B::Buf,
    s1: B::Buf,
    sbar1: B::Buf,
    ubar1: B::Buf,
    dbar2: B::Buf,
    s2: B::Buf,
    sd2: B::Buf,
    sbar2: B::Buf,
    abar2: B::Buf,
    hbar1: B::Buf,
    tmp1: B::Buf,
    tmp2: B::Buf,
    nobias: B::Buf,
    /// Zeros as long as the widest bias (copied over the biases that a formula drops).
    zero_bias: B::Buf,
    tmp_grads: B::Buf,
    loss: B::Buf,
    /// λ ∂P/∂params after [`GradPenalty::penalty`] with gradients.
    pub grads: B::Buf,
}

impl<B: Backend> GradPenalty<B> {
    pub fn new(b: &B, spec: &MlpSpec, n: usize) -> anyhow::Result<Self> {
        anyhow::ensure!(
            spec.sizes.len() == 4 && spec.sizes[3] == 1 && spec.hidden == Act::Tanh,
            "the gradient penalty is written for a critic in → tanh → tanh → 1, not {:?}",
            spec.sizes
        );
        let (l, h1, h2) = (spec.sizes[0], spec.sizes[1], spec.sizes[2]);
        let z = |k: usize| b.zeros(n * k);
        Ok(GradPenalty {
            n,
            layers: spec.layers(n),
            ones: b.upload(&vec![1.0; n])?,
            out: z(1)?,
            h1: z(h1)?,
            h2: z(h2)?,
            v2: z(h2)?,
            delta2: z(h2)?,
            u1: z(h1)?,
            delta1: z(h1)?,
            g: z(l)?,
            gbar: z(l)?,
            dbar1: z(h1)?,
            s1: z(h1)?,
            sbar1: z(h1)?,
            ubar1: z(h1)?,
            dbar2: z(h2)?,
            s2: z(h2)?,
            sd2: z(h2)?,
            sbar2: z(h2)?,
            abar2: z(h2)?,
            hbar1: z(h1)?,
            tmp1: z(h1)?,
            tmp2: z(h2)?,
            nobias: b.zeros(spec.param_count())?,
            zero_bias: b.zeros(h1.max(h2))?,
            tmp_grads: b.zeros(spec.param_count())?,
            loss: b.zeros(1)?,
            grads: b.zeros(spec.param_count())?,
        })
    }

    /// `grads += tmp_grads` after a `linear_backward` into the zeroed `tmp_grads` wrote the
    /// weight (and bias) gradients of layer `(d, at)`; the bias part is dropped unless `bias`.
    fn accumulate(&mut self, b: &B, d: LinearDims, at: ParamAt, bias: bool) -> anyhow::Result<()> {
        if !bias {
            b.copy(&self.zero_bias, 0, &mut self.tmp_grads, at.b, d.b_len())?;
        }
        let n = b.len(&self.grads);
        b.axpy(n, 1.0, &self.tmp_grads, &mut self.grads)?;
        Ok(())
    }

    /// P at the points `z: (n, in)` of the critic `params`; with `weight`, also writes
    /// `weight · ∂P/∂params` into [`GradPenalty::grads`].
    pub fn penalty(
        &mut self,
        b: &B,
        params: &B::Buf,
        z: &B::Buf,
        weight: Option<f32>,
    ) -> anyhow::Result<f32> {
        let [(d1, at1, _), (d2, at2, _), (d3, at3, _)] =
            [self.layers[0], self.layers[1], self.layers[2]];
        let id = Act::Identity;
        let (n1, n2) = (d1.y_len(), d2.y_len());
        b.linear_forward(d1, Act::Tanh, z, params, at1, &mut self.h1)?;
        b.linear_forward(d2, Act::Tanh, &self.h1, params, at2, &mut self.h2)?;
        // g = ∇_z D: the input-gradient pass with dD = 1 (so v₂ = 1 · w₃ on every row)
        b.copy(&self.ones, 0, &mut self.out, 0, self.n)?;
        b.linear_backward(
            d3,
            id,
            &self.h2,
            params,
            at3,
            &self.ones,
            &mut self.out,
            None,
            Some(&mut self.v2),
        )?;
        b.copy(&self.v2, 0, &mut self.delta2, 0, n2)?;
        b.linear_backward(
            d2,
            Act::Tanh,
            &self.h1,
            params,
            at2,
            &self.h2,
            &mut self.delta2,
            None,
            Some(&mut self.u1),
        )?;
        b.copy(&self.u1, 0, &mut self.delta1, 0, n1)?;
        b.linear_backward(
            d1,
            Act::Tanh,
            z,
            params,
            at1,
            &self.h1,
            &mut self.delta1,
            None,
            Some(&mut self.g),
        )?;
        // P = mean (‖g‖ − 1)², ḡ = weight ∂P/∂g
        b.penalty_outer(
            self.n,
            d1.inp,
            weight.unwrap_or(1.0),
            &self.g,
            &mut self.gbar,
            &mut self.loss,
            0,
        )?;
        if weight.is_none() {
            return Ok(b.read(&self.loss)?[0]);
        }
        // the parameters with zero biases, for the products x Wᵀ
        let np = b.len(params);
        b.copy(params, 0, &mut self.nobias, 0, np)?;
        for (d, at, _) in &self.layers {
            b.copy(&self.zero_bias, 0, &mut self.nobias, at.b, d.b_len())?;
        }
        b.fill_zero(&mut self.grads)?;
        // ∂W₁ += δ₁ᵀ ḡ
        b.copy(&self.delta1, 0, &mut self.tmp1, 0, n1)?;
        b.fill_zero(&mut self.tmp_grads)?;
        b.linear_backward(
            d1,
            id,
            &self.gbar,
            params,
            at1,
            &self.h1,
            &mut self.tmp1,
            Some(&mut self.tmp_grads),
            None,
        )?;
        self.accumulate(b, d1, at1, false)?;
        // δ̄₁ = ḡ W₁ᵀ; ū₁ = s₁ ⊙ δ̄₁; s̄₁ = u₁ ⊙ δ̄₁
        b.linear_forward(d1, id, &self.gbar, &self.nobias, at1, &mut self.dbar1)?;
        b.tanh_slope(n1, &self.h1, &mut self.s1)?;
        b.mul(n1, &self.u1, &self.dbar1, &mut self.sbar1)?;
        b.mul(n1, &self.s1, &self.dbar1, &mut self.ubar1)?;
        // ∂W₂ += δ₂ᵀ ū₁
        b.copy(&self.delta2, 0, &mut self.tmp2, 0, n2)?;
        b.fill_zero(&mut self.tmp_grads)?;
        b.linear_backward(
            d2,
            id,
            &self.ubar1,
            params,
            at2,
            &self.h2,
            &mut self.tmp2,
            Some(&mut self.tmp_grads),
            None,
        )?;
        self.accumulate(b, d2, at2, false)?;
        // δ̄₂ = ū₁ W₂ᵀ; ∂w₃ = Σ_rows s₂ ⊙ δ̄₂ (the weight gradient of layer 3 with input s₂ ⊙ δ̄₂
        // and dD = 1); s̄₂ = w₃ ⊙ δ̄₂; ā₂ = −2 h₂ ⊙ s̄₂ ⊙ s₂
        b.linear_forward(d2, id, &self.ubar1, &self.nobias, at2, &mut self.dbar2)?;
        b.tanh_slope(n2, &self.h2, &mut self.s2)?;
        b.mul(n2, &self.s2, &self.dbar2, &mut self.sd2)?;
        b.copy(&self.ones, 0, &mut self.out, 0, self.n)?;
        b.fill_zero(&mut self.tmp_grads)?;
        b.linear_backward(
            d3,
            id,
            &self.sd2,
            params,
            at3,
            &self.ones,
            &mut self.out,
            Some(&mut self.tmp_grads),
            None,
        )?;
        self.accumulate(b, d3, at3, false)?;
        b.mul(n2, &self.dbar2, &self.v2, &mut self.sbar2)?;
        b.tanh_slope_backward(n2, &self.h2, &self.sbar2, &mut self.abar2)?;
        // ∂W₂ += ā₂ᵀ h₁, ∂b₂ = Σ ā₂, h̄₁ = ā₂ W₂
        b.fill_zero(&mut self.tmp_grads)?;
        b.linear_backward(
            d2,
            id,
            &self.h1,
            params,
            at2,
            &self.h2,
            &mut self.abar2,
            Some(&mut self.tmp_grads),
            Some(&mut self.hbar1),
        )?;
        self.accumulate(b, d2, at2, true)?;
        // h̄₁ −= 2 h₁ ⊙ s̄₁; ā₁ = h̄₁ ⊙ s₁ (the tanh backward); ∂W₁ += ā₁ᵀ z, ∂b₁ = Σ ā₁
        b.add_mul(n1, -2.0, &self.h1, &self.sbar1, &mut self.hbar1)?;
        b.fill_zero(&mut self.tmp_grads)?;
        b.linear_backward(
            d1,
            Act::Tanh,
            z,
            params,
            at1,
            &self.h1,
            &mut self.hbar1,
            Some(&mut self.tmp_grads),
            None,
        )?;
        self.accumulate(b, d1, at1, true)?;
        Ok(b.read(&self.loss)?[0])
    }
}
