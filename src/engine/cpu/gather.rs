//! CPU gathered linear layer of the context-modulated encoder input (Sec. 4.1): each sample
//! uses the weights of its group; the backward scatter-adds per-sample gradients per group.

use rayon::prelude::*;

use crate::engine::shapes::{Act, GatherDims};

/// `y[n] = act(W[g(n)] x[n] + b[g(n)])`. `x: (N, in)`, `table: (G, out*in + out)`, `y: (N, out)`.
pub fn forward(d: GatherDims, act: Act, x: &[f32], groups: &[u32], table: &[f32], y: &mut [f32]) {
    let (ni, no, row) = (d.inp, d.out, d.row_len());
    y.par_chunks_mut(no)
        .zip(x.par_chunks(ni))
        .zip(groups.par_iter())
        .with_min_len(64)
        .for_each(|((yr, xr), &g)| {
            let t = &table[g as usize * row..(g as usize + 1) * row];
            for (o, yo) in yr.iter_mut().enumerate() {
                let w = &t[o * ni..(o + 1) * ni];
                let z: f32 = w.iter().zip(xr).map(|(a, b)| a * b).sum::<f32>() + t[no * ni + o];
                *yo = act.apply(z);
            }
        });
}

/// Backward: `dy` becomes dL/dz; `dtable: (G, out*in + out)` replaced by the group sums of
/// the per-sample gradients; `dx: (N, in)` if given.
#[allow(clippy::too_many_arguments)]
pub fn backward(
    d: GatherDims,
    act: Act,
    x: &[f32],
    groups: &[u32],
    table: &[f32],
    y: &[f32],
    dy: &mut [f32],
    dtable: &mut [f32],
    dx: Option<&mut [f32]>,
) {
    let (ni, no, row) = (d.inp, d.out, d.row_len());
    for (g, &yv) in dy.iter_mut().zip(y) {
        *g *= act.grad_from_output(yv);
    }
    let dz: &[f32] = dy;
    let total = dz
        .par_chunks(no)
        .zip(x.par_chunks(ni))
        .zip(groups.par_iter())
        .with_min_len(256)
        .fold(
            || vec![0.0f32; d.groups * row],
            |mut acc, ((zr, xr), &g)| {
                let t = &mut acc[g as usize * row..(g as usize + 1) * row];
                for (o, &gz) in zr.iter().enumerate() {
                    for (w, &xv) in t[o * ni..(o + 1) * ni].iter_mut().zip(xr) {
                        *w += gz * xv;
                    }
                    t[no * ni + o] += gz;
                }
                acc
            },
        )
        .reduce(
            || vec![0.0f32; d.groups * row],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(&b) {
                    *x += y;
                }
                a
            },
        );
    dtable.copy_from_slice(&total);
    if let Some(dx) = dx {
        dx.par_chunks_mut(ni)
            .zip(dz.par_chunks(no))
            .zip(groups.par_iter())
            .with_min_len(64)
            .for_each(|((xr, zr), &g)| {
                let t = &table[g as usize * row..(g as usize + 1) * row];
                xr.fill(0.0);
                for (o, &gz) in zr.iter().enumerate() {
                    for (xv, &w) in xr.iter_mut().zip(&t[o * ni..(o + 1) * ni]) {
                        *xv += gz * w;
                    }
                }
            });
    }
}
