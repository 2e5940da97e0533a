//! CPU expert × learner margin loss (the cross form of L_E's margin term): every pair of an
//! expert and a learner unit vector above the margin adds `u·u′ − margin`, vectorised over 16
//! pairs per step, with the bits of the row-at-a-time loop it replaced.

use rayon::prelude::*;

use super::pairwise::{to_columns, Simd};
use super::reduce;

use crate::engine::shapes::CrossSpec;

/// Cross form: mean over `na·nb` negative pairs of `max(0, u_a·u_b − margin)`; writes
/// `dua: (na, d)`, `dub: (nb, d)`. Two passes (rows of A, then rows of B), no scatter.
///
/// Each pass sweeps the other side's unit vectors as structure-of-arrays columns, 16 pairs per
/// step (the similarities vectorise); only the pairs above the margin then add to the f64
/// loss and gradient, one at a time in index order — the same bits as the row-at-a-time loop
/// [`crate::engine::testing::scalar_cross`] (a test holds them equal).
pub fn cross(spec: &CrossSpec, ua: &[f32], ub: &[f32], dua: &mut [f32], dub: &mut [f32]) -> f32 {
    cross_with(Simd::detect(), spec, ua, ub, dua, dub)
}

/// [`cross`] with the row kernel compiled for `simd` (which the CPU must support).
fn cross_with(
    simd: Simd,
    spec: &CrossSpec,
    ua: &[f32],
    ub: &[f32],
    dua: &mut [f32],
    dub: &mut [f32],
) -> f32 {
    let inv_p = 1.0 / spec.pairs() as f64;
    let loss = cross_side(simd, spec, ua, ub, dua, inv_p);
    cross_side(simd, spec, ub, ua, dub, inv_p);
    (loss * inv_p) as f32
}

/// One pass of [`cross`]: each row `r` of `rows: (n_r, d)` against every row of
/// `others: (n_o, d)`; writes `out[r] = Σ_active other / P` and returns the summed loss.
fn cross_side(
    simd: Simd,
    spec: &CrossSpec,
    rows: &[f32],
    others: &[f32],
    out: &mut [f32],
    inv_p: f64,
) -> f64 {
    match spec.dim {
        1..=4 => cross_side_d::<4>(simd, spec, rows, others, out, inv_p),
        _ => cross_side_d::<8>(simd, spec, rows, others, out, inv_p),
    }
}

/// Pairs per step of the cross sweep.
const CROSS_LANES: usize = 16;

fn cross_side_d<const D: usize>(
    simd: Simd,
    spec: &CrossSpec,
    rows: &[f32],
    others: &[f32],
    out: &mut [f32],
    inv_p: f64,
) -> f64 {
    let d = spec.dim;
    let n_o = others.len() / d;
    let cols = to_columns::<D>(others, n_o, d); // (D, n_o), columns d..D zero
    let per_row = out
        .par_chunks_mut(d)
        .zip(rows.par_chunks(d))
        .map_init(
            || ActiveBuf::new(d, n_o),
            |buf, (o, r)| cross_row_dispatch::<D>(simd, spec.margin, r, &cols, n_o, o, inv_p, buf),
        )
        .collect::<Vec<f64>>();
    reduce::sum_in_order(&per_row)
}

/// One worker's scratch for the AVX-512 cross kernel: the active pairs of a row packed in
/// index order — `loss: (n_o + 16,)` their `sim − margin`, `cols: (d, n_o + 16)` their `u_j`
/// (16 floats of slack: each step stores a whole register).
struct ActiveBuf {
    loss: Vec<f32>,
    cols: Vec<f32>,
    stride: usize,
}

impl ActiveBuf {
    fn new(d: usize, n_o: usize) -> ActiveBuf {
        let stride = n_o + CROSS_LANES;
        ActiveBuf {
            loss: vec![0.0; stride],
            cols: vec![0.0; d * stride],
            stride,
        }
    }
}

/// Runs [`cross_row`] compiled for the detected instruction set (the similarity sweep and its
/// comparison mask vectorise much better with AVX-512's mask registers).
#[allow(clippy::too_many_arguments)]
fn cross_row_dispatch<const D: usize>(
    simd: Simd,
    margin: f32,
    r: &[f32],
    cols: &[f32],
    n_o: usize,
    out: &mut [f32],
    inv_p: f64,
    buf: &mut ActiveBuf,
) -> f64 {
    #[cfg(target_arch = "x86_64")]
    match simd {
        Simd::Avx512 => {
            // SAFETY: `Simd::detect` checked at run time that the CPU supports AVX-512F.
            return unsafe { cross_row_avx512::<D>(margin, r, cols, n_o, out, inv_p, buf) };
        }
        // SAFETY: as above, for AVX2.
        Simd::Avx2 => return unsafe { cross_row_avx2::<D>(margin, r, cols, n_o, out, inv_p) },
        Simd::Baseline => {}
    }
    let _ = (simd, buf);
    cross_row::<D>(margin, r, cols, n_o, out, inv_p)
}

/// [`cross_row`] with the 16 similarities of a step in one AVX-512 register (multiply, then
/// add, in the scalar loop's order: no fused multiply-add, so every similarity has the scalar
/// loop's bits). The pairs above the margin are packed (`vcompressps`) into `buf` in index
/// order — their `sim − margin` and their `u_j` — with no branch per pair; a second loop then
/// adds them to the f64 sums in that order.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn cross_row_avx512<const D: usize>(
    margin: f32,
    r: &[f32],
    cols: &[f32],
    n_o: usize,
    out: &mut [f32],
    inv_p: f64,
    buf: &mut ActiveBuf,
) -> f64 {
    use std::arch::x86_64::*;
    let d = r.len();
    let ur = padded::<D>(r);
    let full = n_o - n_o % CROSS_LANES;
    let stride = buf.stride;
    assert!(cols.len() >= D * n_o && stride >= n_o + CROSS_LANES);
    assert!(buf.loss.len() >= stride && buf.cols.len() >= d * stride);
    let m = _mm512_set1_ps(margin);
    let mut count = 0usize;
    for j0 in (0..full).step_by(CROSS_LANES) {
        let mut c = [_mm512_setzero_ps(); D];
        let mut s = _mm512_setzero_ps();
        for k in 0..D {
            // SAFETY: j0 + 16 <= n_o and k < D, so the 16 floats lie inside `cols` (asserted).
            c[k] = unsafe { _mm512_loadu_ps(cols.as_ptr().add(k * n_o + j0)) };
            s = _mm512_add_ps(s, _mm512_mul_ps(_mm512_set1_ps(ur[k]), c[k]));
        }
        let above = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(s, m);
        // SAFETY: count + 16 <= n_o + 16 <= stride (count <= j0 <= n_o − 16), so each 16-float
        // store lies inside its row of `buf` (asserted).
        unsafe {
            let excess = _mm512_maskz_compress_ps(above, _mm512_sub_ps(s, m));
            _mm512_storeu_ps(buf.loss.as_mut_ptr().add(count), excess);
            for (k, &ck) in c.iter().enumerate().take(d) {
                let packed = _mm512_maskz_compress_ps(above, ck);
                _mm512_storeu_ps(buf.cols.as_mut_ptr().add(k * stride + count), packed);
            }
        }
        count += above.count_ones() as usize;
    }
    let mut state = CrossAcc::<D>::new(d);
    for i in 0..count {
        state.loss += buf.loss[i] as f64;
        for k in 0..d {
            state.grad[k] += buf.cols[k * stride + i] as f64;
        }
    }
    state.tail(margin, &ur, full, cols, n_o);
    state.finish(out, inv_p)
}

/// [`cross_row`] with the 16 similarities of a step in two AVX2 registers (as the AVX-512
/// kernel, multiply then add).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn cross_row_avx2<const D: usize>(
    margin: f32,
    r: &[f32],
    cols: &[f32],
    n_o: usize,
    out: &mut [f32],
    inv_p: f64,
) -> f64 {
    use std::arch::x86_64::*;
    let ur = padded::<D>(r);
    let mut state = CrossAcc::<D>::new(r.len());
    let full = n_o - n_o % CROSS_LANES;
    assert!(cols.len() >= D * n_o);
    let m = _mm256_set1_ps(margin);
    let mut sim = [0.0f32; CROSS_LANES];
    for j0 in (0..full).step_by(CROSS_LANES) {
        let (mut s0, mut s1) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        for (k, &uk) in ur.iter().enumerate() {
            let w = _mm256_set1_ps(uk);
            // SAFETY: j0 + 16 <= n_o and k < D, so the 16 floats lie inside `cols` (asserted).
            let (c0, c1) = unsafe {
                let p = cols.as_ptr().add(k * n_o + j0);
                (_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8)))
            };
            s0 = _mm256_add_ps(s0, _mm256_mul_ps(w, c0));
            s1 = _mm256_add_ps(s1, _mm256_mul_ps(w, c1));
        }
        let lo = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(s0, m)) as u32;
        let hi = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_GT_OQ>(s1, m)) as u32;
        let mut above = lo | (hi << 8);
        if above != 0 {
            // SAFETY: `sim` holds 16 floats.
            unsafe {
                _mm256_storeu_ps(sim.as_mut_ptr(), s0);
                _mm256_storeu_ps(sim.as_mut_ptr().add(8), s1);
            }
            while above != 0 {
                let l = above.trailing_zeros() as usize;
                above &= above - 1;
                state.add(margin, j0 + l, sim[l], cols, n_o);
            }
        }
    }
    state.tail(margin, &ur, full, cols, n_o);
    state.finish(out, inv_p)
}

/// `r` zero-padded to `D`.
#[inline(always)]
fn padded<const D: usize>(r: &[f32]) -> [f32; D] {
    let mut ur = [0.0f32; D];
    ur[..r.len()].copy_from_slice(r);
    ur
}

/// The f64 sums of one row of the cross form, added to in index order of the pairs.
struct CrossAcc<const D: usize> {
    d: usize,
    loss: f64,
    grad: [f64; D],
}

impl<const D: usize> CrossAcc<D> {
    #[inline(always)]
    fn new(d: usize) -> Self {
        CrossAcc {
            d,
            loss: 0.0,
            grad: [0.0; D],
        }
    }

    /// The pair with column `j` is above the margin with similarity `sim`.
    #[inline(always)]
    fn add(&mut self, margin: f32, j: usize, sim: f32, cols: &[f32], n_o: usize) {
        self.loss += (sim - margin) as f64;
        for (k, g) in self.grad.iter_mut().enumerate().take(self.d) {
            *g += cols[k * n_o + j] as f64;
        }
    }

    /// The columns `from..n_o` one at a time.
    #[inline(always)]
    fn tail(&mut self, margin: f32, ur: &[f32; D], from: usize, cols: &[f32], n_o: usize) {
        for j in from..n_o {
            let sim: f32 = (0..D).map(|k| ur[k] * cols[k * n_o + j]).sum();
            if sim > margin {
                self.add(margin, j, sim, cols, n_o);
            }
        }
    }

    /// Writes the row's gradient `Σ u_j / P` and returns its loss sum.
    #[inline(always)]
    fn finish(self, out: &mut [f32], inv_p: f64) -> f64 {
        for (o, g) in out.iter_mut().zip(self.grad) {
            *o = (g * inv_p) as f32;
        }
        self.loss
    }
}

/// One row `r: (d,)` against the columns `cols: (D, n_o)`: writes `out = Σ_active u_j / P`
/// and returns `Σ_active (u_r·u_j − margin)`, both summed in f64 in index order `j`.
fn cross_row<const D: usize>(
    margin: f32,
    r: &[f32],
    cols: &[f32],
    n_o: usize,
    out: &mut [f32],
    inv_p: f64,
) -> f64 {
    let ur = padded::<D>(r);
    let mut state = CrossAcc::<D>::new(r.len());
    let full = n_o - n_o % CROSS_LANES;
    for j0 in (0..full).step_by(CROSS_LANES) {
        // u_r · u_j for 16 j, summed over k in order as the scalar loop does (the zero
        // columns add exact zeros; no fused multiply-add, as there)
        let mut sim = [0.0f32; CROSS_LANES];
        for (k, &uk) in ur.iter().enumerate() {
            let c = &cols[k * n_o + j0..k * n_o + j0 + CROSS_LANES];
            for (s, &ck) in sim.iter_mut().zip(c) {
                *s += uk * ck;
            }
        }
        for (l, &s) in sim.iter().enumerate() {
            if s > margin {
                state.add(margin, j0 + l, s, cols, n_o);
            }
        }
    }
    state.tail(margin, &ur, full, cols, n_o);
    state.finish(out, inv_p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::testing::{scalar_cross, unit_rows};

    /// Every row kernel this CPU can run (AVX-512, AVX2, portable) returns the scalar loop's
    /// bits, at row counts around the 16-pair step and margins that make few, most or all
    /// pairs active.
    #[test]
    fn every_instruction_set_gives_the_scalar_loops_bits() {
        let kernels = Simd::available();
        if !kernels.contains(&Simd::Avx512) {
            crate::engine::testing::skip("no AVX-512 on this CPU: its cross kernel is not run");
        }
        for (na, nb, d) in [
            (1, 1, 2),
            (17, 33, 4),
            (40, 15, 8),
            (9, 100, 3),
            (70, 1100, 4),
            (5, 48, 1),
        ] {
            for margin in [0.5, 0.0, -1.5] {
                let spec = CrossSpec {
                    na,
                    nb,
                    dim: d,
                    margin,
                };
                let (ua, ub) = (unit_rows(3, na, d), unit_rows(4, nb, d));
                let (loss, da, db) = scalar_cross(&spec, &ua, &ub);
                for &simd in &kernels {
                    let (mut ga, mut gb) = (vec![0.0; na * d], vec![0.0; nb * d]);
                    let l = cross_with(simd, &spec, &ua, &ub, &mut ga, &mut gb);
                    let what = format!("{na}x{nb} d={d} margin {margin}");
                    assert_eq!(l.to_bits(), loss.to_bits(), "{what}: loss");
                    assert!(
                        ga.iter().zip(&da).all(|(x, y)| x.to_bits() == y.to_bits()),
                        "{what}: dua"
                    );
                    assert!(
                        gb.iter().zip(&db).all(|(x, y)| x.to_bits() == y.to_bits()),
                        "{what}: dub"
                    );
                }
            }
        }
    }
}
