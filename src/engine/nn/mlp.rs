//! A multi-layer perceptron batched over M independent models, parameters in one flat buffer.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::engine::error::{check_len, Result};
use crate::engine::shapes::{Act, LinearDims, ParamAt};
use crate::engine::Backend;

/// Sizes and activations of an MLP batched over `models`.
#[derive(Clone, Debug, PartialEq)]
pub struct MlpSpec {
    /// Independent networks trained side by side (contexts or seeds).
    pub models: usize,
    /// `[in, hidden.., out]`.
    pub sizes: Vec<usize>,
    /// Activation after every hidden layer.
    pub hidden: Act,
    /// Activation after the last layer.
    pub output: Act,
}

impl MlpSpec {
    /// Layer `l`'s dims for a batch, its parameter offsets and its activation. The flat buffer
    /// is layer-major: for each layer `W (M, out, in)` then `b (M, out)`.
    pub fn layers(&self, batch: usize) -> Vec<(LinearDims, ParamAt, Act)> {
        let mut off = 0;
        let n = self.sizes.len() - 1;
        (0..n)
            .map(|l| {
                let d = LinearDims {
                    models: self.models,
                    batch,
                    inp: self.sizes[l],
                    out: self.sizes[l + 1],
                };
                let at = ParamAt {
                    w: off,
                    b: off + d.w_len(),
                };
                off += d.w_len() + d.b_len();
                (d, at, if l + 1 == n { self.output } else { self.hidden })
            })
            .collect()
    }

    /// Total number of parameters (all models).
    pub fn param_count(&self) -> usize {
        self.layers(1)
            .iter()
            .map(|(d, _, _)| d.w_len() + d.b_len())
            .sum()
    }

    /// PyTorch's default `nn.Linear` init, `U(−1/√in, 1/√in)` for weights and biases, from a seed.
    pub fn init_params(&self, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut p = Vec::with_capacity(self.param_count());
        for (d, _, _) in self.layers(1) {
            let bound = 1.0 / (d.inp as f32).sqrt();
            for _ in 0..d.w_len() + d.b_len() {
                p.push(rng.gen_range(-bound..bound));
            }
        }
        p
    }

    /// Flops of one forward pass over `batch` rows (backward is about twice this).
    pub fn forward_flops(&self, batch: usize) -> f64 {
        self.layers(batch)
            .iter()
            .map(|(d, _, _)| d.forward_flops())
            .sum()
    }
}

/// An MLP with device-resident parameters, gradients and activations for a fixed batch.
pub struct Mlp<B: Backend> {
    pub spec: MlpSpec,
    pub batch: usize,
    layers: Vec<(LinearDims, ParamAt, Act)>,
    /// All parameters, layout of [`MlpSpec::layers`].
    pub params: B::Buf,
    /// dL/dparams after [`Mlp::backward`], same layout.
    pub grads: B::Buf,
    acts: Vec<B::Buf>,
    deltas: Vec<B::Buf>,
}

impl<B: Backend> Mlp<B> {
    /// Allocates everything once for batches of `batch` rows per model.
    pub fn new(b: &B, spec: MlpSpec, batch: usize, seed: u64) -> Result<Self> {
        let params = b.upload(&spec.init_params(seed))?;
        Self::with_params(b, spec, batch, params)
    }

    /// Like [`Mlp::new`] with given parameters (e.g. a copy for a target network).
    pub fn with_params(b: &B, spec: MlpSpec, batch: usize, params: B::Buf) -> Result<Self> {
        check_len("Mlp", "params", b.len(&params), spec.param_count(), || {
            format!("{spec:?}")
        })?;
        let layers = spec.layers(batch);
        let mut acts = Vec::new();
        let mut deltas = Vec::new();
        for (d, _, _) in &layers {
            acts.push(b.zeros(d.y_len())?);
            deltas.push(b.zeros(d.y_len())?);
        }
        Ok(Mlp {
            grads: b.zeros(spec.param_count())?,
            spec,
            batch,
            layers,
            params,
            acts,
            deltas,
        })
    }

    /// `x: (M, B, in)` → [`Mlp::output`] `(M, B, out)`.
    pub fn forward(&mut self, b: &B, x: &B::Buf) -> Result<()> {
        b.mlp_forward(&self.layers, &self.params, x, &mut self.acts)
    }

    /// [`Mlp::forward`] with the parameters `params` of another net of the same spec (e.g.
    /// the trained net, read at this net's batch size without copying them).
    pub fn forward_with(&mut self, b: &B, params: &B::Buf, x: &B::Buf) -> Result<()> {
        check_len(
            "Mlp",
            "params",
            b.len(params),
            self.spec.param_count(),
            || format!("{:?}", self.spec),
        )?;
        b.mlp_forward(&self.layers, params, x, &mut self.acts)
    }

    /// The last forward's output `(M, B, out)`.
    pub fn output(&self) -> &B::Buf {
        self.acts.last().expect("an MLP has at least one layer")
    }

    /// Backward of the last forward on the same `x`: from dL/doutput `(M, B, out)`, writes
    /// [`Mlp::grads`] and, if given, dL/dx `(M, B, in)`.
    pub fn backward(
        &mut self,
        b: &B,
        x: &B::Buf,
        dout: &B::Buf,
        dx: Option<&mut B::Buf>,
    ) -> Result<()> {
        self.backward_impl(b, x, dout, dx, true)
    }

    /// dL/dx `(M, B, in)` only, leaving [`Mlp::grads`] untouched (no weight-gradient GEMMs):
    /// e.g. the actor's gradient through a critic.
    pub fn backward_input(
        &mut self,
        b: &B,
        x: &B::Buf,
        dout: &B::Buf,
        dx: &mut B::Buf,
    ) -> Result<()> {
        self.backward_impl(b, x, dout, Some(dx), false)
    }

    fn backward_impl(
        &mut self,
        b: &B,
        x: &B::Buf,
        dout: &B::Buf,
        dx: Option<&mut B::Buf>,
        weights: bool,
    ) -> Result<()> {
        let last = self.layers.len() - 1;
        let n = b.len(&self.deltas[last]);
        check_len("Mlp::backward", "dout (M, B, out)", b.len(dout), n, || {
            format!("{:?}", self.spec.sizes)
        })?;
        b.copy(dout, 0, &mut self.deltas[last], 0, n)?;
        let mut dx = dx;
        for l in (0..=last).rev() {
            let (d, at, act) = self.layers[l];
            let input = if l == 0 { x } else { &self.acts[l - 1] };
            let (lower, upper) = self.deltas.split_at_mut(l);
            let next_dx = if l == 0 { dx.take() } else { lower.last_mut() };
            b.linear_backward(
                d,
                act,
                input,
                &self.params,
                at,
                &self.acts[l],
                &mut upper[0],
                weights.then_some(&mut self.grads),
                next_dx,
            )?;
        }
        Ok(())
    }
}
