//! CPU fused pairwise margin loss (Eq. 7–8): a blocked, vectorised loop over the upper
//! triangle of pairs with 16 independent lanes, rows in parallel, never materialising N×N.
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
    match spec.dim {
        1..=4 => pairwise_d::<4>(spec, u, factor, phase, du),
        _ => pairwise_d::<8>(spec, u, factor, phase, du),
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
    spec: &PairwiseSpec,
    u: &[f32],
    factor: &[u32],
    phase: &[f32],
    du: &mut [f32],
) -> f32 {
    let n = spec.n;
    let d = spec.dim;
    let cols = to_columns::<D>(u, n, d);
    let simd = Simd::detect();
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

/// The widest vector instruction set of this CPU that the row kernel is compiled for.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Simd {
    Avx512,
    Avx2,
    Baseline,
}

impl Simd {
    pub(super) fn detect() -> Simd {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                return Simd::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                return Simd::Avx2;
            }
        }
        Simd::Baseline
    }
}

/// Runs [`block`] compiled for the detected instruction set, with as many lanes as fit the
/// vector registers (16 with AVX-512's 32 registers, 8 otherwise) so nothing spills.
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
    #[cfg(target_arch = "x86_64")]
    match simd {
        // SAFETY: `Simd::detect` checked at run time that the CPU supports these features.
        Simd::Avx512 => return unsafe { block_avx512::<D>(spec, i, cols, factor, phase, g) },
        // SAFETY: as above.
        Simd::Avx2 => return unsafe { block_avx2::<D>(spec, i, cols, factor, phase, g) },
        Simd::Baseline => {}
    }
    let _ = simd;
    block::<D, 8>(spec, i, cols, factor, phase, g)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn block_avx512<const D: usize>(
    spec: &PairwiseSpec,
    i: usize,
    cols: &[f32],
    factor: &[u32],
    phase: &[f32],
    g: &mut [f32],
) -> f32 {
    block::<D, 16>(spec, i, cols, factor, phase, g)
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
    block::<D, 8>(spec, i, cols, factor, phase, g)
}

/// Rows per block of the sweep.
const R: usize = 2;

/// All pairs `(i, j > i)` of the rows `i0, i0+1`: returns the summed loss and adds dl/du to
/// `g` (columns). The pair inside the block is done first; the sweep over `j >= i0 + 2`
/// loads each column chunk once for both rows and stores each `dl/du_j` chunk once.
#[inline(always)]
fn block<const D: usize, const L: usize>(
    spec: &PairwiseSpec,
    i0: usize,
    cols: &[f32],
    factor: &[u32],
    phase: &[f32],
    g: &mut [f32],
) -> f32 {
    let n = factor.len();
    let mut ui = [[0.0f32; D]; R];
    let (mut fi, mut pi) = ([0u32; R], [0.0f32; R]);
    for r in 0..R {
        for k in 0..D {
            ui[r][k] = cols[k * n + i0 + r];
        }
        fi[r] = factor[i0 + r];
        pi[r] = phase[i0 + r];
    }
    let mut gi = [[0.0f32; D]; R];
    // the pair (i0, i0 + 1)
    let mut loss = {
        let sim: f32 = (0..D).map(|k| ui[0][k] * ui[1][k]).sum();
        let (l, gs) = spec.pair_loss(sim, fi[0] == fi[1], (pi[0] - pi[1]).abs());
        for k in 0..D {
            gi[0][k] += gs * ui[1][k];
            gi[1][k] += gs * ui[0][k];
        }
        l
    };
    let delta = spec.delta;
    let inv_span = 1.0 / (1.0 - delta);
    let (hi, drop, diff) = (
        spec.margin_hi,
        spec.margin_hi - spec.margin_lo,
        spec.diff_margin,
    );
    let mut acc_l = [0.0f32; L];
    let mut acc_g = [[[0.0f32; L]; D]; R];
    let mut j = i0 + R;
    while j + L <= n {
        let f: &[u32; L] = factor[j..j + L].try_into().unwrap();
        let p: &[f32; L] = phase[j..j + L].try_into().unwrap();
        let mut c = [[0.0f32; L]; D];
        for k in 0..D {
            c[k].copy_from_slice(&cols[k * n + j..k * n + j + L]);
        }
        let mut gg = [[0.0f32; L]; R];
        for r in 0..R {
            let mut sim = [0.0f32; L];
            for k in 0..D {
                for l in 0..L {
                    sim[l] += ui[r][k] * c[k][l];
                }
            }
            for l in 0..L {
                let same = f[l] == fi[r];
                let dp = (p[l] - pi[r]).abs();
                let pos = same & (dp < delta);
                let t = ((dp - delta) * inv_span).clamp(0.0, 1.0);
                let eps = if same { hi - drop * t } else { diff };
                let neg = (sim[l] - eps).max(0.0);
                let neg_g = if sim[l] > eps { 1.0 } else { 0.0 };
                acc_l[l] += if pos { 1.0 - sim[l] } else { neg };
                gg[r][l] = if pos { -1.0 } else { neg_g };
            }
        }
        for k in 0..D {
            let gk: &mut [f32] = &mut g[k * n + j..k * n + j + L];
            for l in 0..L {
                let mut add = gk[l];
                for r in 0..R {
                    acc_g[r][k][l] += gg[r][l] * c[k][l];
                    add += gg[r][l] * ui[r][k];
                }
                gk[l] = add;
            }
        }
        j += L;
    }
    loss += acc_l.iter().sum::<f32>();
    for r in 0..R {
        for k in 0..D {
            gi[r][k] += acc_g[r][k].iter().sum::<f32>();
        }
    }
    while j < n {
        for r in 0..R {
            let mut sim = 0.0;
            for k in 0..D {
                sim += ui[r][k] * cols[k * n + j];
            }
            let (l, gs) = spec.pair_loss(sim, factor[j] == fi[r], (phase[j] - pi[r]).abs());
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
