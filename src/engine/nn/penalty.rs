//! The WGAN-GP gradient penalty of a tanh network with one output, with its exact double
//! backprop, composed of the backend's linear kernels and elementwise pieces and kept on the
//! device. The network's first layer is a plain linear layer (TraIRL's critic D(z)) or the
//! context-modulated gathered layer (C-AIRL's reward net g(s; c)).
//!
//! A chain of `L ≥ 2` linear layers, `L − 1` tanh hidden layers, a linear output of width 1,
//! at `n` points `x`, row vectors throughout (`W₀` the first layer's weights: one matrix, or
//! each row's own `W(c)` of the gathered layer):
//!
//! ```text
//! h₋₁ = x,  hₖ = tanh(hₖ₋₁ Wₖᵀ + bₖ) (k < L−1),  D = h_{L−2} w_{L−1}ᵀ + b_{L−1},  sₖ = 1 − hₖ²
//! v_{L−2} = w_{L−1},  δₖ = sₖ ⊙ vₖ,  vₖ₋₁ = δₖ Wₖ,  g = v₋₁ = ∇ₓ D       (the input gradient)
//! P = 1/n Σ (‖g‖ − 1)²,  v̄₋₁ = ḡ = ∂P/∂g
//! up, k = 0 … L−2:   ∂Wₖ += δₖᵀ v̄ₖ₋₁;  δ̄ₖ = v̄ₖ₋₁ Wₖᵀ;  v̄ₖ = sₖ ⊙ δ̄ₖ;  s̄ₖ = vₖ ⊙ δ̄ₖ
//! top:               ∂w_{L−1} = Σ_rows v̄_{L−2}                              (∂b_{L−1} = 0)
//! down, k = L−2 … 0: h̄ₖ = āₖ₊₁ Wₖ₊₁ − 2 hₖ ⊙ s̄ₖ (h̄_{L−2} = −2 h_{L−2} ⊙ s̄_{L−2});
//!                    āₖ = h̄ₖ ⊙ sₖ;  ∂Wₖ += āₖᵀ hₖ₋₁, ∂bₖ += Σ āₖ
//! ```
//!
//! The products `x W` are the linear backward's input gradient, `x Wᵀ` the linear forward on
//! a copy of the parameters with zero biases, the outer-product sums the linear backward's
//! weight gradients (its bias part dropped where the formula has none). The elementwise steps
//! are the backend's `tanh_slope`, `mul`, `tanh_slope_backward` (ā_{L−2}), `add_mul`
//! (h̄ₖ −= 2 hₖ ⊙ s̄ₖ) and `penalty_outer` (P, ḡ); the parts of ∂params are summed on the
//! device, each an `axpy` of a zeroed buffer holding one layer's gradients, in the order of
//! the formulas above. Only P is read back.

use crate::engine::shapes::{Act, GatherDims, LinearDims, ParamAt};
use crate::engine::Backend;

use super::mlp::MlpSpec;

/// The network a [`GradPenalty`] is evaluated on: the parameters of its plain layers (an
/// [`MlpSpec`]'s flat buffer) and, for a gathered first layer, its parameter table
/// `(G, out*in + out)` and every point's row of it `(n,)`.
pub struct PenaltyNet<'a, B: Backend> {
    pub params: &'a B::Buf,
    pub gathered: Option<(&'a B::Buf, &'a B::Idx)>,
}

impl<'a, B: Backend> PenaltyNet<'a, B> {
    /// A network of plain layers only.
    pub fn plain(params: &'a B::Buf) -> Self {
        PenaltyNet {
            params,
            gathered: None,
        }
    }
}

/// The first layer of the chain.
#[derive(Clone, Copy, Debug)]
enum First {
    /// Layer 0 of the plain layers.
    Linear,
    /// The gathered layer; the plain layers follow it.
    Gathered(GatherDims),
}

/// The chain's layers and their parameter-shaped scratch.
struct Layers<B: Backend> {
    first: First,
    /// The plain layers, `(dims, offsets)` in the parameter buffer.
    plain: Vec<(LinearDims, ParamAt)>,
    /// The plain parameters with zero biases, for the products x Wᵀ.
    nobias: B::Buf,
    /// Zeros as long as the widest bias (copied over the biases that a formula drops).
    zero_bias: B::Buf,
    /// One layer's gradients, written by [`Layers::backward`] with weights.
    tmp_grads: B::Buf,
    /// The gathered table with zero biases and its one-layer gradient scratch (gathered
    /// first layer only).
    nobias_table: Option<B::Buf>,
    tmp_dtable: Option<B::Buf>,
}

/// The penalty's buffers for `n` points and the gradients it writes.
pub struct GradPenalty<B: Backend> {
    pub n: usize,
    layers: Layers<B>,
    ones: B::Buf,
    out: B::Buf,
    /// Per hidden layer k = 0 … L−2, `(n, width_k)` each.
    h: Vec<B::Buf>,
    v: Vec<B::Buf>,
    delta: Vec<B::Buf>,
    s: Vec<B::Buf>,
    dbar: Vec<B::Buf>,
    sbar: Vec<B::Buf>,
    vbar: Vec<B::Buf>,
    hbar: Vec<B::Buf>,
    tmp: Vec<B::Buf>,
    /// `(n, in)`: g and ḡ.
    g: B::Buf,
    gbar: B::Buf,
    loss: B::Buf,
    /// λ ∂P/∂params of the plain layers after [`GradPenalty::penalty`] with a weight.
    pub grads: B::Buf,
    /// λ ∂P/∂table of the gathered layer after [`GradPenalty::penalty`] with a weight (for
    /// the descriptor MLP's backward); `None` for a linear first layer.
    pub dtable: Option<B::Buf>,
}

fn check_tanh_chain(spec: &MlpSpec) -> anyhow::Result<()> {
    anyhow::ensure!(
        spec.models == 1
            && spec.sizes.last() == Some(&1)
            && spec.hidden == Act::Tanh
            && spec.output == Act::Identity,
        "the gradient penalty is written for one tanh network with a linear output of 1, not {spec:?}"
    );
    Ok(())
}

impl<B: Backend> GradPenalty<B> {
    /// For the tanh network `spec` (`in → tanh … → 1`, at least one hidden layer).
    pub fn new(b: &B, spec: &MlpSpec, n: usize) -> anyhow::Result<Self> {
        check_tanh_chain(spec)?;
        anyhow::ensure!(
            spec.sizes.len() >= 3,
            "the gradient penalty needs a hidden layer, not sizes {:?}",
            spec.sizes
        );
        Self::build(b, First::Linear, spec, n)
    }

    /// For the network of a tanh gathered layer `dims` (`in → out`; its batch is replaced by
    /// `n`) and the tanh trunk `trunk` (`out → … → 1`) behind it: C-AIRL's g(s; c).
    pub fn gathered(b: &B, dims: GatherDims, trunk: &MlpSpec, n: usize) -> anyhow::Result<Self> {
        check_tanh_chain(trunk)?;
        anyhow::ensure!(
            trunk.sizes[0] == dims.out,
            "the trunk's input {} is not the gathered layer's width {}",
            trunk.sizes[0],
            dims.out
        );
        Self::build(
            b,
            First::Gathered(GatherDims { batch: n, ..dims }),
            trunk,
            n,
        )
    }

    fn build(b: &B, first: First, spec: &MlpSpec, n: usize) -> anyhow::Result<Self> {
        let plain: Vec<(LinearDims, ParamAt)> = spec
            .layers(n)
            .into_iter()
            .map(|(d, at, _)| (d, at))
            .collect();
        // the input's width and those of the hidden layers h₀ … h_{L−2}
        let (inp, mut widths) = match first {
            First::Linear => (spec.sizes[0], Vec::new()),
            First::Gathered(d) => (d.inp, vec![d.out]),
        };
        widths.extend(plain[..plain.len() - 1].iter().map(|(d, _)| d.out));
        let per_layer = || -> anyhow::Result<Vec<B::Buf>> {
            widths.iter().map(|&w| Ok(b.zeros(n * w)?)).collect()
        };
        let widest = widths.iter().copied().max().unwrap_or(1);
        let table = |d: &GatherDims| b.zeros(d.groups * d.row_len());
        let (nobias_table, tmp_dtable, dtable) = match &first {
            First::Linear => (None, None, None),
            First::Gathered(d) => (Some(table(d)?), Some(table(d)?), Some(table(d)?)),
        };
        let np = spec.param_count();
        Ok(GradPenalty {
            n,
            layers: Layers {
                first,
                plain,
                nobias: b.zeros(np)?,
                zero_bias: b.zeros(widest)?,
                tmp_grads: b.zeros(np)?,
                nobias_table,
                tmp_dtable,
            },
            ones: b.upload(&vec![1.0; n])?,
            out: b.zeros(n)?,
            h: per_layer()?,
            v: per_layer()?,
            delta: per_layer()?,
            s: per_layer()?,
            dbar: per_layer()?,
            sbar: per_layer()?,
            vbar: per_layer()?,
            hbar: per_layer()?,
            tmp: per_layer()?,
            g: b.zeros(n * inp)?,
            gbar: b.zeros(n * inp)?,
            loss: b.zeros(1)?,
            grads: b.zeros(np)?,
            dtable,
        })
    }

    /// The penalty P at the points `x: (n, in)` of `net`; with `weight`, also writes
    /// `weight · ∂P/∂params` into [`GradPenalty::grads`] (and [`GradPenalty::dtable`]).
    pub fn penalty(
        &mut self,
        b: &B,
        net: PenaltyNet<'_, B>,
        x: &B::Buf,
        weight: Option<f32>,
    ) -> anyhow::Result<f32> {
        let gathered = matches!(self.layers.first, First::Gathered(_));
        anyhow::ensure!(
            net.gathered.is_some() == gathered,
            "the penalty was built for {} gathered first layer",
            if gathered { "a" } else { "no" }
        );
        let GradPenalty {
            n,
            layers,
            ones,
            out,
            h,
            v,
            delta,
            s,
            dbar,
            sbar,
            vbar,
            hbar,
            tmp,
            g,
            gbar,
            loss,
            grads,
            dtable,
        } = self;
        let (n, top) = (*n, h.len()); // top: chain layer of the output, L − 1
        let (d_top, at_top) = layers.plain_of(top).expect("the output layer is plain");
        // forward: hₖ
        for k in 0..top {
            let (below, rest) = h.split_at_mut(k);
            let input = if k == 0 { x } else { &below[k - 1] };
            layers.forward(b, k, Act::Tanh, &net, false, input, &mut rest[0])?;
        }
        // g = ∇ₓ D: the input-gradient pass with dD = 1 (so v_{L−2} = w_{L−1} on every row)
        b.copy(ones, 0, out, 0, n)?;
        b.linear_backward(
            d_top,
            Act::Identity,
            &h[top - 1],
            net.params,
            at_top,
            ones,
            out,
            None,
            Some(&mut v[top - 1]),
        )?;
        for k in (0..top).rev() {
            b.copy(&v[k], 0, &mut delta[k], 0, b.len(&v[k]))?;
            let input = if k == 0 { x } else { &h[k - 1] };
            let (below, _) = v.split_at_mut(k);
            let dx = if k == 0 { &mut *g } else { &mut below[k - 1] };
            layers.backward(
                b,
                k,
                Act::Tanh,
                &net,
                input,
                &h[k],
                &mut delta[k],
                false,
                Some(dx),
            )?;
        }
        // P = mean (‖g‖ − 1)², ḡ = weight ∂P/∂g
        b.penalty_outer(n, b.len(g) / n, weight.unwrap_or(1.0), g, gbar, loss, 0)?;
        if weight.is_none() {
            return Ok(b.read(loss)?[0]);
        }
        layers.zero_biased_copies(b, &net)?;
        b.fill_zero(grads)?;
        if let Some(dt) = dtable.as_mut() {
            b.fill_zero(dt)?;
        }
        // up: ∂Wₖ += δₖᵀ v̄ₖ₋₁; δ̄ₖ = v̄ₖ₋₁ Wₖᵀ; v̄ₖ = sₖ ⊙ δ̄ₖ; s̄ₖ = vₖ ⊙ δ̄ₖ
        for k in 0..top {
            let len = b.len(&h[k]);
            let (below, rest) = vbar.split_at_mut(k);
            let vbar_prev = if k == 0 { &*gbar } else { &below[k - 1] };
            b.copy(&delta[k], 0, &mut tmp[k], 0, len)?;
            layers.backward(
                b,
                k,
                Act::Identity,
                &net,
                vbar_prev,
                &h[k],
                &mut tmp[k],
                true,
                None,
            )?;
            layers.accumulate(b, k, false, grads, dtable.as_mut())?;
            layers.forward(b, k, Act::Identity, &net, true, vbar_prev, &mut dbar[k])?;
            b.tanh_slope(len, &h[k], &mut s[k])?;
            b.mul(len, &v[k], &dbar[k], &mut sbar[k])?;
            b.mul(len, &s[k], &dbar[k], &mut rest[0])?;
        }
        // top: ∂w_{L−1} = Σ_rows v̄_{L−2} (the output layer's weight gradient with input
        // v̄_{L−2} and dD = 1)
        b.copy(ones, 0, out, 0, n)?;
        b.fill_zero(&mut layers.tmp_grads)?;
        b.linear_backward(
            d_top,
            Act::Identity,
            &vbar[top - 1],
            net.params,
            at_top,
            ones,
            out,
            Some(&mut layers.tmp_grads),
            None,
        )?;
        layers.accumulate(b, top, false, grads, dtable.as_mut())?;
        // down: ā_{L−2} = −2 h ⊙ s̄ ⊙ s directly; below it h̄ₖ = āₖ₊₁ Wₖ₊₁ − 2 hₖ ⊙ s̄ₖ
        let len = b.len(&h[top - 1]);
        b.tanh_slope_backward(len, &h[top - 1], &sbar[top - 1], &mut hbar[top - 1])?;
        for k in (0..top).rev() {
            let act = if k == top - 1 {
                Act::Identity // h̄ holds ā already
            } else {
                b.add_mul(b.len(&h[k]), -2.0, &h[k], &sbar[k], &mut hbar[k])?;
                Act::Tanh
            };
            let input = if k == 0 { x } else { &h[k - 1] };
            let (below, rest) = hbar.split_at_mut(k);
            let dx = if k == 0 {
                None
            } else {
                Some(&mut below[k - 1])
            };
            layers.backward(b, k, act, &net, input, &h[k], &mut rest[0], true, dx)?;
            layers.accumulate(b, k, true, grads, dtable.as_mut())?;
        }
        Ok(b.read(loss)?[0])
    }
}

impl<B: Backend> Layers<B> {
    /// The plain layer of chain layer `k` (`None` for a gathered layer 0).
    fn plain_of(&self, k: usize) -> Option<(LinearDims, ParamAt)> {
        match self.first {
            First::Linear => Some(self.plain[k]),
            First::Gathered(_) if k == 0 => None,
            First::Gathered(_) => Some(self.plain[k - 1]),
        }
    }

    /// Chain layer `k`'s forward `y = act(x Wₖᵀ + bₖ)`; with `nobias`, on the zero-bias
    /// copies of [`Layers::zero_biased_copies`].
    #[allow(clippy::too_many_arguments)]
    fn forward(
        &self,
        b: &B,
        k: usize,
        act: Act,
        net: &PenaltyNet<'_, B>,
        nobias: bool,
        x: &B::Buf,
        y: &mut B::Buf,
    ) -> anyhow::Result<()> {
        match (self.plain_of(k), self.first, net.gathered) {
            (Some((d, at)), _, _) => {
                let params = if nobias { &self.nobias } else { net.params };
                b.linear_forward(d, act, x, params, at, y)?;
            }
            (None, First::Gathered(d), Some((table, groups))) => {
                let table = match (&self.nobias_table, nobias) {
                    (Some(t), true) => t,
                    _ => table,
                };
                b.gather_linear_forward(d, act, x, groups, table, y)?;
            }
            _ => unreachable!("checked: a gathered layer 0 has its table"),
        }
        Ok(())
    }

    /// Chain layer `k`'s backward from `dy` (overwritten with dL/dz) at input `x` and
    /// output `y`: with `weights`, its gradients into the zeroed `tmp_grads` (a gathered
    /// layer writes `tmp_dtable` always); dL/dx into `dx` when given.
    #[allow(clippy::too_many_arguments)]
    fn backward(
        &mut self,
        b: &B,
        k: usize,
        act: Act,
        net: &PenaltyNet<'_, B>,
        x: &B::Buf,
        y: &B::Buf,
        dy: &mut B::Buf,
        weights: bool,
        dx: Option<&mut B::Buf>,
    ) -> anyhow::Result<()> {
        match (self.plain_of(k), self.first, net.gathered) {
            (Some((d, at)), _, _) => {
                if weights {
                    b.fill_zero(&mut self.tmp_grads)?;
                }
                let grads = weights.then_some(&mut self.tmp_grads);
                b.linear_backward(d, act, x, net.params, at, y, dy, grads, dx)?;
            }
            (None, First::Gathered(d), Some((table, groups))) => {
                let scratch = self
                    .tmp_dtable
                    .as_mut()
                    .expect("a gathered layer's scratch");
                b.gather_linear_backward(d, act, x, groups, table, y, dy, scratch, dx)?;
            }
            _ => unreachable!("checked: a gathered layer 0 has its table"),
        }
        Ok(())
    }

    /// Adds the gradients that the last [`Layers::backward`] with weights wrote to `grads`
    /// (a plain layer) or `dtable` (the gathered one); the bias part is dropped unless `bias`.
    fn accumulate(
        &mut self,
        b: &B,
        k: usize,
        bias: bool,
        grads: &mut B::Buf,
        dtable: Option<&mut B::Buf>,
    ) -> anyhow::Result<()> {
        match (self.plain_of(k), self.first, dtable) {
            (Some((d, at)), _, _) => {
                if !bias {
                    b.copy(&self.zero_bias, 0, &mut self.tmp_grads, at.b, d.b_len())?;
                }
                b.axpy(b.len(grads), 1.0, &self.tmp_grads, grads)?;
            }
            (None, First::Gathered(d), Some(dt)) => {
                let tmp = self
                    .tmp_dtable
                    .as_mut()
                    .expect("a gathered layer's scratch");
                if !bias {
                    zero_table_biases(b, d, &self.zero_bias, tmp)?;
                }
                b.axpy(d.groups * d.row_len(), 1.0, tmp, dt)?;
            }
            _ => unreachable!("a gathered layer 0 has its gradient buffer"),
        }
        Ok(())
    }

    /// The plain parameters (and the gathered table) with zero biases.
    fn zero_biased_copies(&mut self, b: &B, net: &PenaltyNet<'_, B>) -> anyhow::Result<()> {
        b.copy(net.params, 0, &mut self.nobias, 0, b.len(net.params))?;
        for (d, at) in &self.plain {
            b.copy(&self.zero_bias, 0, &mut self.nobias, at.b, d.b_len())?;
        }
        if let (First::Gathered(d), Some((table, _)), Some(t)) =
            (self.first, net.gathered, self.nobias_table.as_mut())
        {
            b.copy(table, 0, t, 0, d.groups * d.row_len())?;
            zero_table_biases(b, d, &self.zero_bias, t)?;
        }
        Ok(())
    }
}

/// Zeros the bias `b(c)` of every row of a gathered layer's table `(G, out*in + out)`.
fn zero_table_biases<B: Backend>(
    b: &B,
    d: GatherDims,
    zeros: &B::Buf,
    table: &mut B::Buf,
) -> anyhow::Result<()> {
    for g in 0..d.groups {
        b.copy(zeros, 0, table, g * d.row_len() + d.out * d.inp, d.out)?;
    }
    Ok(())
}
