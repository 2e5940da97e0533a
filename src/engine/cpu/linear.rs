//! CPU linear layer batched over models: the backend's GEMM ([`super::gemm`]) for wide
//! layers, a hand loop for skinny heads.

use rayon::prelude::*;

use super::gemm::{gemm, GemmLib};
use crate::engine::shapes::{Act, LinearDims, ParamAt};

/// Outputs this narrow or narrower use the hand-written loop (GEMM libraries are slow there).
const SKINNY_OUT: usize = 4;

/// One model: its GEMMs use the whole pool. Several: one model per thread, each GEMM on it.
fn parallel_gemm(models: usize) -> bool {
    models == 1
}

/// Model `m`'s block of `len` values of an `(M, ..)` buffer.
fn block(buf: &[f32], m: usize, len: usize) -> &[f32] {
    &buf[m * len..(m + 1) * len]
}

/// `f(m, block m of out)` for each model's block of `len` values: on the calling thread for
/// one model, one model per thread for several (see [`parallel_gemm`]).
fn per_model(models: usize, out: &mut [f32], len: usize, f: impl Fn(usize, &mut [f32]) + Sync) {
    if models == 1 {
        f(0, out);
    } else {
        out.par_chunks_mut(len)
            .enumerate()
            .for_each(|(m, om)| f(m, om));
    }
}

/// `y = act(x W^T + b)`. `x: (M, B, in)`, `w: (M, out, in)`, `b: (M, out)`, `y: (M, B, out)`.
#[allow(clippy::too_many_arguments)]
pub fn forward(
    lib: GemmLib,
    d: LinearDims,
    act: Act,
    x: &[f32],
    params: &[f32],
    at: ParamAt,
    y: &mut [f32],
) {
    let par = parallel_gemm(d.models);
    let one = |m: usize, ym: &mut [f32]| {
        let xm = block(x, m, d.batch * d.inp); // (B, in)
        forward_model(lib, d, act, xm, params, at, m, par, ym);
    };
    per_model(d.models, y, d.batch * d.out, one);
}

/// [`forward`] of model `m` alone: `xm: (B, in)` → `ym: (B, out)`, its GEMMs on the whole
/// pool when `par`.
#[allow(clippy::too_many_arguments)]
fn forward_model(
    lib: GemmLib,
    d: LinearDims,
    act: Act,
    xm: &[f32],
    params: &[f32],
    at: ParamAt,
    m: usize,
    par: bool,
    ym: &mut [f32],
) {
    let (nb, ni, no) = (d.batch, d.inp, d.out);
    let wm = &params[at.w + m * no * ni..at.w + (m + 1) * no * ni]; // (out, in)
    let bm = &params[at.b + m * no..at.b + (m + 1) * no]; // (out,)

    // With several models each runs single-threaded: work in row blocks so the GEMM, the
    // bias and the activation of a block happen while it is in cache.
    let rows_per_block = if par { nb } else { 128 };
    for (yb, xb) in ym
        .chunks_mut(rows_per_block * no)
        .zip(xm.chunks(rows_per_block * ni))
    {
        let rows = yb.len() / no;
        if no <= SKINNY_OUT {
            skinny_forward(xb, wm, yb, ni, no);
        } else {
            // y (rows, out) = x (rows, in) · W^T
            gemm(lib, yb, (rows, no, ni), false, xb, false, wm, true, par);
        }
        // the product (one FMA chain per 512-deep block of `in`) plus the bias is one f32
        // addition: for `in` ≤ 512 the same bits as accumulating onto rows of the bias
        act.add_bias_apply(yb, bm);
    }
}

/// Every layer of an MLP's forward, `x: (M, B, in)` → `acts[l]: (M, B, out_l)`: for several
/// models one task per model runs its whole stack, layer after layer, while its activations
/// are in cache (one hand-off to the pool per pass instead of one per layer); the same
/// per-model work, so the same bits as [`forward`] layer by layer.
pub fn mlp_forward(
    lib: GemmLib,
    layers: &[(LinearDims, ParamAt, Act)],
    params: &[f32],
    x: &[f32],
    acts: &mut [Vec<f32>],
) {
    let models = layers[0].0.models;
    // per model, its block of every layer's output
    let mut blocks: Vec<Vec<&mut [f32]>> = (0..models).map(|_| Vec::new()).collect();
    for (buf, (d, _, _)) in acts.iter_mut().zip(layers) {
        for (m, chunk) in buf.chunks_mut(d.batch * d.out).enumerate() {
            blocks[m].push(chunk);
        }
    }
    // one model: its GEMMs on the whole pool, from the calling thread (as [`per_model`])
    let par = parallel_gemm(models);
    let stack = |(m, mut outs): (usize, Vec<&mut [f32]>)| {
        for (l, &(d, at, act)) in layers.iter().enumerate() {
            let (done, rest) = outs.split_at_mut(l);
            let input: &[f32] = if l == 0 {
                block(x, m, d.batch * d.inp)
            } else {
                done[l - 1]
            };
            forward_model(lib, d, act, input, params, at, m, par, rest[0]);
        }
    };
    if models == 1 {
        blocks.into_iter().enumerate().for_each(stack);
    } else {
        blocks.into_par_iter().enumerate().for_each(stack);
    }
}

/// `y[b, o] = x[b, :] · w[o, :]` for a few outputs, rows in parallel.
fn skinny_forward(x: &[f32], w: &[f32], y: &mut [f32], ni: usize, no: usize) {
    y.par_chunks_mut(no * 64)
        .zip(x.par_chunks(ni * 64))
        .for_each(|(yc, xc)| {
            for (yr, xr) in yc.chunks_exact_mut(no).zip(xc.chunks_exact(ni)) {
                for (o, yo) in yr.iter_mut().enumerate() {
                    *yo = dot(xr, &w[o * ni..(o + 1) * ni]);
                }
            }
        });
}

/// Dot product with 8 independent accumulators (vectorises).
#[inline]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// Backward of [`forward`]. `dy: (M, B, out)` becomes dL/dz; writes `dw: (M, out, in)`,
/// `db: (M, out)` and, if given, `dx: (M, B, in)`.
#[allow(clippy::too_many_arguments)]
pub fn backward(
    lib: GemmLib,
    d: LinearDims,
    act: Act,
    x: &[f32],
    params: &[f32],
    at: ParamAt,
    y: &[f32],
    dy: &mut [f32],
    weights: Option<(&mut [f32], &mut [f32])>,
    dx: Option<&mut [f32]>,
) {
    let (nb, ni, no) = (d.batch, d.inp, d.out);
    // One model: a parallel pass for act'. Several: each model fuses act' with its bias sum.
    let fused = d.models > 1;
    if act != Act::Identity && !fused {
        dy.par_chunks_mut(4096)
            .zip(y.par_chunks(4096))
            .for_each(|(g, yv)| act.scale_by_grad(g, yv));
    }
    let w_all = &params[at.w..at.w + d.w_len()];
    let par = parallel_gemm(d.models);
    let grads = |m: usize, dzm: &mut [f32], dwm: &mut [f32], dbm: &mut [f32]| {
        let xm = block(x, m, nb * ni); // (B, in)
        let ym = block(y, m, nb * no); // (B, out)
        dbm.fill(0.0);
        if fused && act != Act::Identity {
            for (row, yr) in dzm.chunks_exact_mut(no).zip(ym.chunks_exact(no)) {
                act.scale_by_grad(row, yr);
                for (b, g) in dbm.iter_mut().zip(row.iter()) {
                    *b += g;
                }
            }
        } else {
            for row in dzm.chunks_exact(no) {
                for (b, g) in dbm.iter_mut().zip(row) {
                    *b += g;
                }
            }
        }
        let dzm: &[f32] = dzm; // (B, out)
        if no <= SKINNY_OUT {
            dwm.fill(0.0);
            for (zr, xr) in dzm.chunks_exact(no).zip(xm.chunks_exact(ni)) {
                for (o, &g) in zr.iter().enumerate() {
                    for (w, &xv) in dwm[o * ni..(o + 1) * ni].iter_mut().zip(xr) {
                        *w += g * xv;
                    }
                }
            }
        } else {
            // dW (out, in) = dz^T (out, B) · x (B, in)
            gemm(lib, dwm, (no, ni, nb), false, dzm, true, xm, false, par);
        }
    };
    match weights {
        Some((dw, db)) if d.models == 1 => grads(0, dy, dw, db),
        Some((dw, db)) => dy
            .par_chunks_mut(nb * no)
            .zip(dw.par_chunks_mut(no * ni))
            .zip(db.par_chunks_mut(no))
            .enumerate()
            .for_each(|(m, ((dzm, dwm), dbm))| grads(m, dzm, dwm, dbm)),
        // no weight gradients: only act' (which the fused path would have applied)
        None if fused && act != Act::Identity => dy
            .par_chunks_mut(nb * no)
            .zip(y.par_chunks(nb * no))
            .for_each(|(dzm, ym)| act.scale_by_grad(dzm, ym)),
        None => {}
    }
    let dz: &[f32] = dy;
    if let Some(dx) = dx {
        let one = |m: usize, dxm: &mut [f32]| {
            let dzm = block(dz, m, nb * no);
            let wm = block(w_all, m, no * ni);
            if no <= SKINNY_OUT {
                dxm.par_chunks_mut(ni * 64)
                    .zip(dzm.par_chunks(no * 64))
                    .for_each(|(xc, zc)| {
                        for (xr, zr) in xc.chunks_exact_mut(ni).zip(zc.chunks_exact(no)) {
                            xr.fill(0.0);
                            for (o, &g) in zr.iter().enumerate() {
                                for (xv, &w) in xr.iter_mut().zip(&wm[o * ni..(o + 1) * ni]) {
                                    *xv += g * w;
                                }
                            }
                        }
                    });
            } else {
                // dx (B, in) = dz (B, out) · W (out, in)
                gemm(lib, dxm, (nb, ni, no), false, dzm, false, wm, false, par);
            }
        };
        per_model(d.models, dx, nb * ni, one);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::testing::uniform;

    /// The whole stack per model gives the bits of the layers one after another, for several
    /// models and for one, with a skinny head (the hand loop) and a wide hidden layer.
    #[test]
    fn mlp_forward_is_the_layers_one_by_one() {
        for models in [3, 1] {
            let sizes = [5, 16, 9, 2];
            let acts = [Act::Relu, Act::Tanh, Act::Identity];
            let batch = 130;
            let mut off = 0;
            let layers: Vec<(LinearDims, ParamAt, Act)> = (0..3)
                .map(|l| {
                    let d = LinearDims {
                        models,
                        batch,
                        inp: sizes[l],
                        out: sizes[l + 1],
                    };
                    let at = ParamAt {
                        w: off,
                        b: off + d.w_len(),
                    };
                    off += d.w_len() + d.b_len();
                    (d, at, acts[l])
                })
                .collect();
            let params = uniform(1, off, -0.7, 0.7);
            let x = uniform(2, models * batch * sizes[0], -2.0, 2.0);
            let mut fused: Vec<Vec<f32>> = layers
                .iter()
                .map(|(d, _, _)| vec![0.0; d.y_len()])
                .collect();
            mlp_forward(GemmLib::Faer, &layers, &params, &x, &mut fused);
            let mut input = x.clone();
            for (l, &(d, at, act)) in layers.iter().enumerate() {
                let mut y = vec![0.0; d.y_len()];
                forward(GemmLib::Faer, d, act, &input, &params, at, &mut y);
                assert_eq!(y, fused[l], "models {models}, layer {l}");
                input = y;
            }
        }
    }
}
