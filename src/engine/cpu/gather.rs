//! CPU gathered linear layer of the context-modulated encoder input (Sec. 4.1): each sample
//! uses the weights of its group; the backward scatter-adds per-sample gradients per group.
//!
//! The inner loops run along the output features (contiguous after transposing each group's
//! `W (out, in)` to `(in, out)` once per call), so they vectorise.

use rayon::prelude::*;

use super::reduce;

use crate::engine::shapes::{Act, GatherDims};

/// `W(c_v)^T` of every group: `(G, in, out)`.
fn transposed_weights(d: &GatherDims, table: &[f32]) -> Vec<f32> {
    let (ni, no, row) = (d.inp, d.out, d.row_len());
    let mut wt = vec![0.0f32; d.groups * ni * no];
    for g in 0..d.groups {
        for o in 0..no {
            for k in 0..ni {
                wt[(g * ni + k) * no + o] = table[g * row + o * ni + k];
            }
        }
    }
    wt
}

/// `f(out row n, input row n, g(n))` for every sample `n`, samples in parallel; rows of
/// `out_len` and `in_len` values.
fn per_sample(
    out: &mut [f32],
    out_len: usize,
    input: &[f32],
    in_len: usize,
    groups: &[u32],
    f: impl Fn(&mut [f32], &[f32], usize) + Sync + Send,
) {
    out.par_chunks_mut(out_len)
        .zip(input.par_chunks(in_len))
        .zip(groups.par_iter())
        .with_min_len(64)
        .for_each(|((or, ir), &g)| f(or, ir, g as usize));
}

/// `y[n] = act(W[g(n)] x[n] + b[g(n)])`. `x: (N, in)`, `table: (G, out*in + out)`, `y: (N, out)`.
pub fn forward(d: GatherDims, act: Act, x: &[f32], groups: &[u32], table: &[f32], y: &mut [f32]) {
    let (ni, no, row) = (d.inp, d.out, d.row_len());
    let wt = transposed_weights(&d, table);
    per_sample(y, no, x, ni, groups, |yr, xr, g| {
        yr.copy_from_slice(&table[g * row + no * ni..(g + 1) * row]);
        for (k, &xv) in xr.iter().enumerate() {
            let w = &wt[(g * ni + k) * no..(g * ni + k + 1) * no];
            for (yo, &wv) in yr.iter_mut().zip(w) {
                *yo += wv * xv;
            }
        }
        act.apply_in_place(yr);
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
    act.scale_by_grad(dy, y);
    let dz: &[f32] = dy;
    // per group: dW^T (in, out) then db (out)
    let per_group = ni * no + no;
    // per-chunk accumulators over fixed row ranges, summed in chunk order (deterministic)
    let partials = reduce::ordered_fold(
        groups.len(),
        256,
        || vec![0.0f32; d.groups * per_group],
        |acc, n| {
            let (zr, xr, g) = (
                &dz[n * no..(n + 1) * no],
                &x[n * ni..(n + 1) * ni],
                groups[n],
            );
            let t = &mut acc[g as usize * per_group..(g as usize + 1) * per_group];
            let (wt, b) = t.split_at_mut(ni * no);
            for (k, &xv) in xr.iter().enumerate() {
                for (w, &gz) in wt[k * no..(k + 1) * no].iter_mut().zip(zr) {
                    *w += gz * xv;
                }
            }
            for (bo, &gz) in b.iter_mut().zip(zr) {
                *bo += gz;
            }
        },
    );
    let total = reduce::add_in_order(partials);
    for g in 0..d.groups {
        let t = &total[g * per_group..(g + 1) * per_group];
        let out = &mut dtable[g * row..(g + 1) * row];
        for o in 0..no {
            for k in 0..ni {
                out[o * ni + k] = t[k * no + o];
            }
        }
        out[no * ni..].copy_from_slice(&t[ni * no..]);
    }
    if let Some(dx) = dx {
        let wt = transposed_weights(&d, table);
        per_sample(dx, ni, dz, no, groups, |xr, zr, g| {
            for (k, xv) in xr.iter_mut().enumerate() {
                *xv = super::dot(zr, &wt[(g * ni + k) * no..(g * ni + k + 1) * no]);
            }
        });
    }
}
