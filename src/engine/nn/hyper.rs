//! The context-modulated input layer of Sec. 4.1: a small MLP maps each factor value's
//! descriptor `c` to `W(c), b(c)`; every sample uses its value's parameters,
//! `h₁ = σ(W(c) s + b(c))`. The table is computed once per value, gathered per sample, and its
//! gradient scatter-added per value before flowing back into the small MLP.

use crate::engine::error::Result;
use crate::engine::shapes::{Act, GatherDims};
use crate::engine::Backend;

use super::mlp::{Mlp, MlpSpec};

/// Samples in their contexts, what a context-conditioned layer reads: the descriptor table
/// `(G, c_dim)`, the samples `x: (N, in)` and each sample's row of the table `groups: (N,)`.
pub struct InContext<'a, B: Backend> {
    pub descriptors: &'a B::Buf,
    pub x: &'a B::Buf,
    pub groups: &'a B::Idx,
}

impl<'a, B: Backend> InContext<'a, B> {
    pub fn new(descriptors: &'a B::Buf, x: &'a B::Buf, groups: &'a B::Idx) -> Self {
        InContext {
            descriptors,
            x,
            groups,
        }
    }
}

impl<B: Backend> Clone for InContext<'_, B> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<B: Backend> Copy for InContext<'_, B> {}

pub struct HyperLayer<B: Backend> {
    pub dims: GatherDims,
    pub act: Act,
    /// Descriptor `(G, c_dim)` → table row `(G, out*in + out)`.
    pub ctx: Mlp<B>,
    y: B::Buf,
    dy: B::Buf,
    dtable: B::Buf,
}

impl<B: Backend> HyperLayer<B> {
    /// `groups` factor values with descriptors of `c_dim`, samples of `inp` → `out` features,
    /// `hidden` sizes of the descriptor MLP (ReLU), batches of `batch` samples.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        b: &B,
        groups: usize,
        c_dim: usize,
        hidden: &[usize],
        inp: usize,
        out: usize,
        act: Act,
        batch: usize,
        seed: u64,
    ) -> Result<Self> {
        let dims = GatherDims {
            groups,
            batch,
            inp,
            out,
        };
        let mut sizes = vec![c_dim];
        sizes.extend_from_slice(hidden);
        sizes.push(dims.row_len());
        let spec = MlpSpec {
            models: 1,
            sizes,
            hidden: Act::Relu,
            output: Act::Identity,
        };
        Ok(HyperLayer {
            ctx: Mlp::new(b, spec, groups, seed)?,
            y: b.zeros(batch * out)?,
            dy: b.zeros(batch * out)?,
            dtable: b.zeros(groups * dims.row_len())?,
            dims,
            act,
        })
    }

    /// `rows.x: (N, in)` in their contexts → [`HyperLayer::output`] `(N, out)`.
    pub fn forward(&mut self, b: &B, rows: InContext<'_, B>) -> Result<()> {
        self.ctx.forward(b, rows.descriptors)?;
        b.gather_linear_forward(
            self.dims,
            self.act,
            rows.x,
            rows.groups,
            self.ctx.output(),
            &mut self.y,
        )
    }

    pub fn output(&self) -> &B::Buf {
        &self.y
    }

    /// From dL/doutput `(N, out)`: writes `ctx.grads` and, if given, dL/dx `(N, in)`.
    pub fn backward(
        &mut self,
        b: &B,
        rows: InContext<'_, B>,
        dout: &B::Buf,
        dx: Option<&mut B::Buf>,
    ) -> Result<()> {
        b.copy(dout, 0, &mut self.dy, 0, self.dims.batch * self.dims.out)?;
        b.gather_linear_backward(
            self.dims,
            self.act,
            rows.x,
            rows.groups,
            self.ctx.output(),
            &self.y,
            &mut self.dy,
            &mut self.dtable,
            dx,
        )?;
        self.ctx.backward(b, rows.descriptors, &self.dtable, None)
    }
}
