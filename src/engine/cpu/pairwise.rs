//! CPU fused pairwise margin loss (Eq. 7–8): a blocked, vectorised loop over the upper
//! triangle of pairs with 8 independent lanes, rows in parallel, never materialising N×N. One
//! kernel source, compiled for AVX2 + FMA (the kernel of every CPU with them, AVX-512 ones
//! included) and for the baseline: the same bits on any x86-64 CPU.
//!
//! Layout: the unit vectors are transposed to structure-of-arrays columns (`d` columns of
//! length N) so the inner loop over `j` reads contiguous memory. Each row `i` visits
//! `j > i` once, accumulates `dL/du_i` in registers and scatters `dL/du_j` into a per-thread
//! accumulator per fixed chunk of rows, summed in chunk order at the end (see [`super::reduce`]).

use super::reduce;

use crate::engine::shapes::PairwiseSpec;

/// Per-thread accumulator: gradient columns `(d, N)` and the loss sum.
struct Acc {
    g: Vec<f32>,
    loss: f64,
}

/// Mean loss over the `N(N−1)/2` pairs; writes `du: (N, d)` = dL/du.
///
/// Dimensions below 4 run the 4-wide kernel on zero-padded columns (zeros change no
/// similarity): LLVM vectorises the 2-wide kernel poorly (measured 2.5× slower than 4-wide).
pub fn pairwise(
    spec: &PairwiseSpec,
    u: &[f32],
    factor: &[u32],
    phase: &[f32],
    du: &mut [f32],
) -> f32 {
    pairwise_with(Simd::detect(), spec, u, factor, phase, du)
}

/// [`pairwise`] with the row kernel compiled for `simd` (which the CPU must support).
fn pairwise_with(
    simd: Simd,
    spec: &PairwiseSpec,
    u: &[f32],
    factor: &[u32],
    phase: &[f32],
    du: &mut [f32],
) -> f32 {
    match spec.dim {
        1..=4 => pairwise_d::<4>(simd, spec, u, factor, phase, du),
        _ => pairwise_d::<8>(simd, spec, u, factor, phase, du),
    }
}

/// `(N, d)` row-major → `D >= d` columns of length N (columns `d..D` zero).
pub(super) fn to_columns<const D: usize>(u: &[f32], n: usize, d: usize) -> Vec<f32> {
    let mut cols = vec![0.0f32; D * n];
    for (i, row) in u.chunks_exact(d).enumerate() {
        for (k, &v) in row.iter().enumerate() {
            cols[k * n + i] = v;
        }
    }
    cols
}

fn pairwise_d<const D: usize>(
    simd: Simd,
    spec: &PairwiseSpec,
    u: &[f32],
    factor: &[u32],
    phase: &[f32],
    du: &mut [f32],
) -> f32 {
    let n = spec.n;
    let d = spec.dim;
    let cols = to_columns::<D>(u, n, d);
    // Rows come in blocks of R = 2 (sharing every load of the j sweep); block t and block
    // nb-1-t together cost about the same as any other pair of blocks: balanced tasks. With N
    // odd the last row starts no pairs of its own (all of its pairs have smaller rows).
    let nb = n / 2;
    let tasks = nb.div_ceil(2);
    // fixed chunks of tasks, combined in index order: the same bits under any load
    let partials = reduce::ordered_fold(
        tasks,
        8,
        || Acc {
            g: vec![0.0; D * n],
            loss: 0.0,
        },
        |acc, t| {
            let (a, b) = (t, nb - 1 - t);
            let l = block_dispatch::<D>(simd, spec, 2 * a, &cols, factor, phase, &mut acc.g);
            acc.loss += l as f64;
            if b != a {
                let l = block_dispatch::<D>(simd, spec, 2 * b, &cols, factor, phase, &mut acc.g);
                acc.loss += l as f64;
            }
        },
    );
    let loss = reduce::sum_in_order(&partials.iter().map(|a| a.loss).collect::<Vec<_>>());
    let acc = Acc {
        g: reduce::add_in_order(partials.into_iter().map(|a| a.g).collect()),
        loss,
    };
    let inv_p = 1.0 / spec.pairs() as f64;
    for i in 0..n {
        for k in 0..d {
            du[i * d + k] = (acc.g[k * n + i] as f64 * inv_p) as f32;
        }
    }
    (acc.loss * inv_p) as f32
}

/// The widest vector instruction set of this CPU: which compiled row kernel of the margin
/// losses runs (pairwise: [`RowKernel`]; the cross form: `cross_row_dispatch`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Simd {
    /// AVX-512F, with AVX2 and FMA.
    Avx512,
    /// AVX2 and FMA.
    Avx2,
    /// The build's baseline (SSE2 on x86-64), or another architecture.
    Baseline,
}

impl Simd {
    pub(super) fn detect() -> Simd {
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma");
            if avx2 && std::arch::is_x86_feature_detected!("avx512f") {
                return Simd::Avx512;
            }
            if avx2 {
                return Simd::Avx2;
            }
        }
        Simd::Baseline
    }

    /// Every instruction set this CPU runs, the baseline first.
    #[cfg(test)]
    pub(super) fn available() -> Vec<Simd> {
        let mut all = vec![Simd::Baseline];
        if matches!(Simd::detect(), Simd::Avx2 | Simd::Avx512) {
            all.push(Simd::Avx2);
        }
        if Simd::detect() == Simd::Avx512 {
            all.push(Simd::Avx512);
        }
        all
    }
}

/// The compiled versions of the pairwise row kernel [`block`]: one source, the same
/// arithmetic in the same order, so the same bits from each.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RowKernel {
    /// Compiled for AVX2 + FMA: the kernel of every CPU that has them, AVX-512 ones included
    /// (a 16-lane AVX-512 sweep would sum the lanes in another order: other bits).
    Avx2,
    /// Compiled for the build's baseline.
    Portable,
}

impl RowKernel {
    fn of(simd: Simd) -> RowKernel {
        match simd {
            Simd::Avx512 | Simd::Avx2 => RowKernel::Avx2,
            Simd::Baseline => RowKernel::Portable,
        }
    }
}

/// Runs [`block`] compiled for the kernel of `simd`.
#[allow(clippy::too_many_arguments)]
fn block_dispatch<const D: usize>(
    simd: Simd,
    spec: &PairwiseSpec,
    i: usize,
    cols: &[f32],
    factor: &[u32],
    phase: &[f32],
    g: &mut [f32],
) -> f32 {
    match RowKernel::of(simd) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Simd::detect` checked at run time that the CPU has AVX2 and FMA.
        RowKernel::Avx2 => unsafe { block_avx2::<D>(spec, i, cols, factor, phase, g) },
        _ => block::<D>(spec, i, cols, factor, phase, g),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn block_avx2<const D: usize>(
    spec: &PairwiseSpec,
    i: usize,
    cols: &[f32],
    factor: &[u32],
    phase: &[f32],
    g: &mut [f32],
) -> f32 {
    block::<D>(spec, i, cols, factor, phase, g)
}

/// Rows per block of the sweep.
const R: usize = 2;

/// Columns per step of the sweep, and its accumulator lanes: lane `l` sums the pairs with the
/// columns `j ≡ i0 + 2 + l (mod 8)` in index order (row `i0` before row `i0 + 1` at each
/// column). Eight floats fill an AVX2 register; the 17 accumulators of d = 8 fit its 16
/// registers with little spilling.
const L: usize = 8;

/// The two rows of a block and the loss's constants, shared by every step of the sweep.
struct Rows<const D: usize> {
    u: [[f32; D]; R],
    factor: [u32; R],
    phase: [f32; R],
    delta: f32,
    inv_span: f32,
    hi: f32,
    drop: f32,
    diff: f32,
}

/// The sweep's running sums: the loss and `dl/du` of both rows, per lane.
struct Sums<const D: usize> {
    loss: [f32; L],
    grad: [[[f32; L]; D]; R],
}

/// All pairs `(i, j > i)` of the rows `i0, i0+1`: returns the summed loss and adds dl/du to
/// `g` (columns). The pair inside the block is done first; the sweep over `j >= i0 + 2`
/// loads each column chunk once for both rows and stores each `dl/du_j` chunk once, `L`
/// columns per [`step`], then the last columns one at a time.
#[inline(always)]
fn block<const D: usize>(
    spec: &PairwiseSpec,
    i0: usize,
    cols: &[f32],
    factor: &[u32],
    phase: &[f32],
    g: &mut [f32],
) -> f32 {
    let n = factor.len();
    let mut rows = Rows::<D> {
        u: [[0.0; D]; R],
        factor: [0; R],
        phase: [0.0; R],
        delta: spec.delta,
        inv_span: 1.0 / (1.0 - spec.delta),
        hi: spec.margin_hi,
        drop: spec.margin_hi - spec.margin_lo,
        diff: spec.diff_margin,
    };
    for r in 0..R {
        for k in 0..D {
            rows.u[r][k] = cols[k * n + i0 + r];
        }
        rows.factor[r] = factor[i0 + r];
        rows.phase[r] = phase[i0 + r];
    }
    let ui = rows.u;
    let mut gi = [[0.0f32; D]; R];
    // the pair (i0, i0 + 1)
    let mut loss = {
        let sim: f32 = (0..D).map(|k| ui[0][k] * ui[1][k]).sum();
        let (l, gs) = spec.pair_loss(
            sim,
            rows.factor[0] == rows.factor[1],
            (rows.phase[0] - rows.phase[1]).abs(),
        );
        for k in 0..D {
            gi[0][k] += gs * ui[1][k];
            gi[1][k] += gs * ui[0][k];
        }
        l
    };
    let mut sums = Sums::<D> {
        loss: [0.0; L],
        grad: [[[0.0; L]; D]; R],
    };
    let mut j = i0 + R;
    while j + L <= n {
        step::<D>(&rows, j, cols, factor, phase, g, &mut sums);
        j += L;
    }
    loss += sums.loss.iter().sum::<f32>();
    let grad = &sums.grad;
    for r in 0..R {
        for k in 0..D {
            gi[r][k] += grad[r][k].iter().sum::<f32>();
        }
    }
    while j < n {
        for r in 0..R {
            let mut sim = 0.0;
            for k in 0..D {
                sim += ui[r][k] * cols[k * n + j];
            }
            let (l, gs) = spec.pair_loss(
                sim,
                factor[j] == rows.factor[r],
                (phase[j] - rows.phase[r]).abs(),
            );
            loss += l;
            for k in 0..D {
                gi[r][k] += gs * cols[k * n + j];
                g[k * n + j] += gs * ui[r][k];
            }
        }
        j += 1;
    }
    for r in 0..R {
        for k in 0..D {
            g[k * n + i0 + r] += gi[r][k];
        }
    }
    loss
}

/// The pairs of both rows with the `L` columns from `j`: adds their losses and `dl/du_i` to
/// `sums` (column `j + l` into lane `l`) and their `dl/du_j` to `g`. Kept apart from
/// [`block`], it vectorises whole: every lane operation of a step is one AVX2 instruction.
#[inline(always)]
fn step<const D: usize>(
    rows: &Rows<D>,
    j: usize,
    cols: &[f32],
    factor: &[u32],
    phase: &[f32],
    g: &mut [f32],
    sums: &mut Sums<D>,
) {
    let n = factor.len();
    let f: &[u32; L] = factor[j..j + L].try_into().unwrap();
    let p: &[f32; L] = phase[j..j + L].try_into().unwrap();
    let mut c = [[0.0f32; L]; D];
    for k in 0..D {
        c[k].copy_from_slice(&cols[k * n + j..k * n + j + L]);
    }
    let (u, fr, pr) = (&rows.u, &rows.factor, &rows.phase);
    let mut gg = [[0.0f32; L]; R];
    for r in 0..R {
        let mut sim = [0.0f32; L];
        for k in 0..D {
            for l in 0..L {
                sim[l] += u[r][k] * c[k][l];
            }
        }
        for l in 0..L {
            let same = f[l] == fr[r];
            let dp = (p[l] - pr[r]).abs();
            let pos = same & (dp < rows.delta);
            let t = ((dp - rows.delta) * rows.inv_span).clamp(0.0, 1.0);
            let eps = if same {
                rows.hi - rows.drop * t
            } else {
                rows.diff
            };
            let neg = (sim[l] - eps).max(0.0);
            let neg_g = if sim[l] > eps { 1.0 } else { 0.0 };
            sums.loss[l] += if pos { 1.0 - sim[l] } else { neg };
            gg[r][l] = if pos { -1.0 } else { neg_g };
        }
    }
    let grad = &mut sums.grad;
    for k in 0..D {
        let gk: &mut [f32] = &mut g[k * n + j..k * n + j + L];
        for l in 0..L {
            let mut add = gk[l];
            for r in 0..R {
                grad[r][k][l] += gg[r][l] * c[k][l];
                add += gg[r][l] * u[r][k];
            }
            gk[l] = add;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::testing::{ints, skip, uniform, unit_rows};

    /// A problem with positives, margin-active and inactive negatives in every block: few
    /// factors and phases close enough that many same-factor pairs fall within δ.
    fn problem(n: usize, d: usize, seed: u64) -> (PairwiseSpec, Vec<f32>, Vec<u32>, Vec<f32>) {
        let spec = PairwiseSpec::paper(n, d);
        let u = unit_rows(seed, n, d);
        let factor = ints(seed + 1, n, 2);
        let phase = uniform(seed + 2, n, 0.0, 0.25);
        (spec, u, factor, phase)
    }

    fn same_bits(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    /// Every CPU with AVX2 and FMA runs the one AVX2 kernel, AVX-512 ones too: no kernel of
    /// the default dispatch sums in an order of its own instruction set.
    #[test]
    fn every_avx2_cpu_runs_the_same_kernel() {
        assert_eq!(RowKernel::of(Simd::Avx512), RowKernel::Avx2);
        assert_eq!(RowKernel::of(Simd::Avx2), RowKernel::Avx2);
        assert_eq!(RowKernel::of(Simd::Baseline), RowKernel::Portable);
    }

    /// The kernel the default dispatch picks on this CPU, and every other one it can run
    /// (AVX2 and the baseline compilation of the same source), give the same bits for the
    /// whole loss — the loss and `du` — at sizes around the step and the reduction's chunks.
    #[test]
    fn every_instruction_set_gives_the_baselines_bits() {
        let kernels = Simd::available();
        if kernels.len() == 1 {
            skip("no AVX2 + FMA on this CPU: only the portable kernel runs");
        }
        assert_eq!(kernels.last(), Some(&Simd::detect()));
        for (n, d) in [
            (2, 1),
            (3, 2),
            (19, 4),
            (64, 3),
            (101, 8),
            (257, 5),
            (1000, 4),
        ] {
            let (spec, u, factor, phase) = problem(n, d, 7 + n as u64);
            let mut want = vec![0.0; n * d];
            let loss = pairwise_with(Simd::Baseline, &spec, &u, &factor, &phase, &mut want);
            for &simd in &kernels {
                let mut du = vec![0.0; n * d];
                let l = pairwise_with(simd, &spec, &u, &factor, &phase, &mut du);
                assert_eq!(l.to_bits(), loss.to_bits(), "{simd:?} n={n} d={d}: loss");
                assert!(same_bits(&du, &want), "{simd:?} n={n} d={d}: du");
            }
        }
    }
}
