//! CPU elementwise and row-wise kernels: L2 normalisation, cosine, losses, AdamW, Polyak.

use rayon::prelude::*;

use super::reduce;
use crate::engine::shapes::AdamStep;

/// Chunk size for parallel elementwise loops.
const CHUNK: usize = 1 << 14;

/// Smallest norm used in `z / ‖z‖` (the same guard as `torch.nn.functional.normalize`).
pub const NORM_EPS: f32 = 1e-12;

/// `u = z / max(‖z‖, 1e-12)` per row. `z, u: (rows, dim)`, `norms: (rows,)`.
pub fn l2_normalize(dim: usize, z: &[f32], u: &mut [f32], norms: &mut [f32]) {
    for ((zr, ur), nr) in z
        .chunks_exact(dim)
        .zip(u.chunks_exact_mut(dim))
        .zip(norms.iter_mut())
    {
        let n = zr.iter().map(|v| v * v).sum::<f32>().sqrt().max(NORM_EPS);
        *nr = n;
        for (o, &v) in ur.iter_mut().zip(zr) {
            *o = v / n;
        }
    }
}

/// `dz = (du − u (u·du)) / ‖z‖` per row (zero Jacobian term when the guard was active is
/// ignored; norms below 1e-12 do not occur for trained encoders).
pub fn l2_normalize_backward(dim: usize, u: &[f32], norms: &[f32], du: &[f32], dz: &mut [f32]) {
    for (((ur, gr), zr), &n) in u
        .chunks_exact(dim)
        .zip(du.chunks_exact(dim))
        .zip(dz.chunks_exact_mut(dim))
        .zip(norms)
    {
        let proj: f32 = ur.iter().zip(gr).map(|(a, b)| a * b).sum();
        for ((o, &uv), &g) in zr.iter_mut().zip(ur).zip(gr) {
            *o = (g - uv * proj) / n;
        }
    }
}

/// `out[i] = a[i] · b[i]` per row.
pub fn rowwise_dot(dim: usize, a: &[f32], b: &[f32], out: &mut [f32]) {
    for ((ar, br), o) in a
        .chunks_exact(dim)
        .zip(b.chunks_exact(dim))
        .zip(out.iter_mut())
    {
        *o = ar.iter().zip(br).map(|(x, y)| x * y).sum();
    }
}

/// The mean over `x` of a per-element loss `term(x, target, grad)`, which also writes the
/// element's gradient: f64 sums per chunk, added in order.
fn mean_loss(
    x: &[f32],
    target: &[f32],
    grad: &mut [f32],
    term: impl Fn(f32, f32, &mut f32) -> f32 + Sync,
) -> f32 {
    let per_chunk = grad
        .par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK).zip(target.par_chunks(CHUNK)))
        .map(|(g, (x, t))| {
            let mut s = 0.0f64;
            for ((g, &x), &t) in g.iter_mut().zip(x).zip(t) {
                s += term(x, t, g) as f64;
            }
            s
        })
        .collect::<Vec<f64>>();
    let sum = reduce::sum_in_order(&per_chunk);
    (sum / x.len() as f64) as f32
}

/// Mean squared error; writes `dpred = 2 (pred − target) / n`, returns the mean.
pub fn mse(pred: &[f32], target: &[f32], dpred: &mut [f32]) -> f32 {
    let scale = 2.0 / pred.len() as f32;
    mean_loss(pred, target, dpred, |p, t, g| {
        let e = p - t;
        *g = scale * e;
        e * e
    })
}

/// `softplus(x) = ln(1 + e^x)`, stable for large |x|.
#[inline(always)]
pub fn softplus(x: f32) -> f32 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// BCE on logits, mean over n: `softplus(x) − y x`; writes `dlogits = (σ(x) − y)/n`.
pub fn bce_logits(logits: &[f32], labels: &[f32], dlogits: &mut [f32]) -> f32 {
    let inv_n = 1.0 / logits.len() as f32;
    mean_loss(logits, labels, dlogits, |x, y, g| {
        *g = (sigmoid(x) - y) * inv_n;
        softplus(x) - y * x
    })
}

/// Mean of `x`, accumulated in f64.
pub fn mean(x: &[f32]) -> f32 {
    let per_chunk = x
        .par_chunks(CHUNK)
        .map(|c| c.iter().map(|&v| v as f64).sum::<f64>())
        .collect::<Vec<f64>>();
    let s = reduce::sum_in_order(&per_chunk);
    (s / x.len() as f64) as f32
}

/// One AdamW step over flat buffers (see [`AdamStep`]).
pub fn adam(step: &AdamStep, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    let (c1, c2) = step.corrections();
    let s = *step;
    p.par_chunks_mut(CHUNK)
        .zip(g.par_chunks(CHUNK))
        .zip(m.par_chunks_mut(CHUNK).zip(v.par_chunks_mut(CHUNK)))
        .for_each(|((p, g), (m, v))| {
            for i in 0..p.len() {
                adam_one(&s, c1, c2, &mut p[i], g[i], &mut m[i], &mut v[i]);
            }
        });
}

/// AdamW on one scalar; the same sequence of f32 operations as `shaders/optim.wgsl`.
#[inline(always)]
pub fn adam_one(s: &AdamStep, c1: f32, c2: f32, p: &mut f32, g: f32, m: &mut f32, v: &mut f32) {
    let mut x = *p;
    x -= s.lr * s.weight_decay * x;
    let mn = s.beta1 * *m + (1.0 - s.beta1) * g;
    let vn = s.beta2 * *v + (1.0 - s.beta2) * g * g;
    let mhat = mn / c1;
    let vhat = vn / c2;
    x -= s.lr * mhat / (vhat.sqrt() + s.eps);
    *p = x;
    *m = mn;
    *v = vn;
}

/// `target ← (1 − tau) target + tau source`.
pub fn polyak(tau: f32, source: &[f32], target: &mut [f32]) {
    target
        .par_chunks_mut(CHUNK)
        .zip(source.par_chunks(CHUNK))
        .for_each(|(t, s)| {
            for (t, &s) in t.iter_mut().zip(s) {
                *t = (1.0 - tau) * *t + tau * s;
            }
        });
}

/// `y ← y + alpha x` (same lengths).
pub fn axpy(alpha: f32, x: &[f32], y: &mut [f32]) {
    y.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK))
        .for_each(|(y, x)| {
            for (y, &x) in y.iter_mut().zip(x) {
                *y += alpha * x;
            }
        });
}
