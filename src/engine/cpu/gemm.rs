//! The CPU backend's GEMM, row-major f32: faer (pure Rust, always built) or a CBLAS
//! `cblas_sgemm` — OpenBLAS (`--features openblas`, Debian's libopenblas) or Intel MKL
//! (`--features mkl`, the PyPI wheel), which is then the build's default.
//!
//! Every library gives results that do not depend on the number of threads, so a run is the
//! same bits at any `run.threads`: faer splits only the output tiles; a CBLAS library runs
//! single-threaded (its own pool would fight rayon's) on output tiles of a fixed size
//! ([`TILE_ROWS`] × [`TILE_COLS`]) spread over rayon's pool when the GEMM is parallel, and
//! as one call when it is not (the M-batched layers: one model per thread). MKL runs in its
//! conditional-numerical-reproducibility mode.
//!
//! faer's results do not depend on the SIMD level either, on x86-64 CPUs with AVX2 and FMA:
//! it picks AVX-512 or AVX2 kernels at run time, but both compute each element as the same
//! fused multiply-add chain over k in blocks of 512 (a test holds faer to that chain), and
//! its AVX-512 paths for small and matrix × vector products are cargo features this build
//! leaves off. OpenBLAS and MKL pick their kernels by CPU model: other bits on other CPUs
//! (MKL's reproducible mode here is `MKL_CBWR_AUTO`, which holds only on one CPU).

#[cfg(all(feature = "openblas", feature = "mkl"))]
compile_error!("features `openblas` and `mkl` both provide cblas_sgemm: enable one");

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

use super::simd_state::after_gemm;

/// A GEMM library of the CPU backend.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GemmLib {
    Faer,
    OpenBlas,
    Mkl,
}

impl GemmLib {
    /// The build's GEMM: the CBLAS library of `--features openblas|mkl`, else faer.
    pub const BUILD: GemmLib = if cfg!(feature = "mkl") {
        GemmLib::Mkl
    } else if cfg!(feature = "openblas") {
        GemmLib::OpenBlas
    } else {
        GemmLib::Faer
    };

    /// Every GEMM this build links (the bench times each against the others).
    pub fn available() -> &'static [GemmLib] {
        match Self::BUILD {
            GemmLib::Faer => &[GemmLib::Faer],
            GemmLib::OpenBlas => &[GemmLib::Faer, GemmLib::OpenBlas],
            GemmLib::Mkl => &[GemmLib::Faer, GemmLib::Mkl],
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            GemmLib::Faer => "faer",
            GemmLib::OpenBlas => "openblas",
            GemmLib::Mkl => "mkl",
        }
    }

    /// A library by name (`faer`, `openblas`, `mkl`), refused when this build does not link it.
    pub fn parse(name: &str) -> anyhow::Result<Self> {
        let lib = match name {
            "faer" => GemmLib::Faer,
            "openblas" => GemmLib::OpenBlas,
            "mkl" => GemmLib::Mkl,
            other => anyhow::bail!("unknown GEMM library `{other}`; valid: faer, openblas, mkl"),
        };
        anyhow::ensure!(
            Self::available().contains(&lib),
            "this build has no `{name}` GEMM; rebuild with `--features {name}` (docs/setup.md, GEMM libraries)"
        );
        Ok(lib)
    }
}

/// Output tile of one CBLAS call in a parallel GEMM: fixed, so the tiles (and the bits) are
/// the same at any thread count. 512 × 128 keeps MKL within ≈ 3% of one whole call on the
/// SAC shapes (measured single-threaded: 151 vs 155 GFLOP/s at 1024 × 256 × 256) while a
/// batch of 1024 still gives 4 tiles.
pub const TILE_ROWS: usize = 512;
pub const TILE_COLS: usize = 128;

/// One GEMM `c = [c +] op(a) · op(b)` on row-major matrices: `c` is (m, n); `op(a)` is
/// (m, k), stored (m, k) or, with `ta`, (k, m); `op(b)` is (k, n), stored (k, n) or, with
/// `tb`, (n, k). `accumulate` adds to `c`, else `c` is overwritten (its old values, NaN
/// included, are ignored). `parallel` spreads the work over rayon's pool; otherwise it runs on
/// the calling thread (the M-batched layers run one model per thread).
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    lib: GemmLib,
    c: &mut [f32],
    (m, n, k): (usize, usize, usize),
    accumulate: bool,
    a: &[f32],
    ta: bool,
    b: &[f32],
    tb: bool,
    parallel: bool,
) {
    assert!(
        c.len() == m * n && a.len() == m * k && b.len() == k * n,
        "gemm shapes"
    );
    match lib {
        GemmLib::Faer => faer_gemm(c, (m, n, k), accumulate, a, ta, b, tb, parallel),
        #[cfg(any(feature = "openblas", feature = "mkl"))]
        GemmLib::OpenBlas | GemmLib::Mkl => {
            cblas::gemm(c, (m, n, k), accumulate, a, ta, b, tb, parallel)
        }
        // `GemmLib::available` lists no CBLAS library in this build
        #[cfg(not(any(feature = "openblas", feature = "mkl")))]
        GemmLib::OpenBlas | GemmLib::Mkl => {
            unreachable!("{lib:?} GEMM requested in a build without `--features openblas|mkl`")
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn faer_gemm(
    c: &mut [f32],
    (m, n, k): (usize, usize, usize),
    accumulate: bool,
    a: &[f32],
    ta: bool,
    b: &[f32],
    tb: bool,
    parallel: bool,
) {
    let a = if ta {
        MatRef::from_row_major_slice(a, k, m).transpose()
    } else {
        MatRef::from_row_major_slice(a, m, k)
    };
    let b = if tb {
        MatRef::from_row_major_slice(b, n, k).transpose()
    } else {
        MatRef::from_row_major_slice(b, k, n)
    };
    let par = if parallel { Par::rayon(0) } else { Par::Seq };
    let accum = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    matmul(
        MatMut::from_row_major_slice_mut(c, m, n),
        accum,
        a,
        b,
        1.0f32,
        par,
    );
    after_gemm(par);
}

#[cfg(any(feature = "openblas", feature = "mkl"))]
mod cblas {
    use rayon::prelude::*;

    use super::super::simd_state::clear_upper_state;
    use super::{TILE_COLS, TILE_ROWS};

    const ROW_MAJOR: i32 = 101;
    const NO_TRANS: i32 = 111;
    const TRANS: i32 = 112;

    #[cfg_attr(feature = "openblas", link(name = "openblas"))]
    #[cfg_attr(feature = "mkl", link(name = "mkl_rt"))]
    extern "C" {
        #[allow(clippy::too_many_arguments)]
        fn cblas_sgemm(
            order: i32,
            ta: i32,
            tb: i32,
            m: i32,
            n: i32,
            k: i32,
            alpha: f32,
            a: *const f32,
            lda: i32,
            b: *const f32,
            ldb: i32,
            beta: f32,
            c: *mut f32,
            ldc: i32,
        );
    }

    #[cfg(feature = "openblas")]
    fn single_threaded() {
        extern "C" {
            fn openblas_set_num_threads(n: i32);
        }
        // SAFETY: a plain setter of OpenBLAS's thread count.
        unsafe { openblas_set_num_threads(1) }
    }

    #[cfg(feature = "mkl")]
    fn single_threaded() {
        extern "C" {
            fn MKL_Set_Threading_Layer(layer: i32) -> i32;
            fn MKL_CBWR_Set(settings: i32) -> i32;
        }
        const MKL_THREADING_SEQUENTIAL: i32 = 1;
        const MKL_CBWR_AUTO: i32 = 2;
        const MKL_CBWR_SUCCESS: i32 = 0;
        // SAFETY: MKL's service setters, called once before MKL's first computation.
        unsafe {
            MKL_Set_Threading_Layer(MKL_THREADING_SEQUENTIAL);
            let status = MKL_CBWR_Set(MKL_CBWR_AUTO);
            assert_eq!(
                status, MKL_CBWR_SUCCESS,
                "MKL refused its reproducible mode"
            );
        }
    }

    fn int(x: usize) -> i32 {
        i32::try_from(x).expect("GEMM dimension fits a BLAS int")
    }

    /// `c` as a raw pointer that tiles writing disjoint regions may share across threads.
    #[derive(Clone, Copy)]
    struct Out(*mut f32);
    // SAFETY: every tile writes only its own rows × columns of `c` (see `gemm`).
    unsafe impl Send for Out {}
    unsafe impl Sync for Out {}

    impl Out {
        /// The pointer `i` values in (a method, so closures capture the `Send` wrapper).
        fn at(self, i: usize) -> *mut f32 {
            self.0.wrapping_add(i)
        }
    }

    #[allow(clippy::too_many_arguments)]
    pub(super) fn gemm(
        c: &mut [f32],
        (m, n, k): (usize, usize, usize),
        accumulate: bool,
        a: &[f32],
        ta: bool,
        b: &[f32],
        tb: bool,
        parallel: bool,
    ) {
        static INIT: std::sync::Once = std::sync::Once::new();
        INIT.call_once(single_threaded);
        if m == 0 || n == 0 {
            return;
        }
        let (lda, ldb) = (if ta { m } else { k }, if tb { k } else { n });
        let out = Out(c.as_mut_ptr());
        // rows [r0, r0+rows) × columns [j0, j0+cols) of c: rows of op(a) are rows of `a` (or
        // with ta its columns), columns of op(b) are columns of `b` (or with tb its rows)
        let tile = |(r0, rows, j0, cols): (usize, usize, usize, usize)| {
            let a_at = if ta { r0 } else { r0 * lda };
            let b_at = if tb { j0 * ldb } else { j0 };
            // SAFETY: the caller asserted c: m×n, a: m·k, b: k·n values; this tile reads
            // op(a) rows r0..r0+rows and op(b) columns j0..j0+cols, all inside `a` and `b`
            // with their leading dimensions, and writes only its own block of `c` (ldc = n);
            // the tiles of one call are disjoint.
            unsafe {
                cblas_sgemm(
                    ROW_MAJOR,
                    if ta { TRANS } else { NO_TRANS },
                    if tb { TRANS } else { NO_TRANS },
                    int(rows),
                    int(cols),
                    int(k),
                    1.0,
                    a.as_ptr().add(a_at),
                    int(lda.max(1)),
                    b.as_ptr().add(b_at),
                    int(ldb.max(1)),
                    if accumulate { 1.0 } else { 0.0 },
                    out.at(r0 * n + j0),
                    int(n),
                );
            }
            clear_upper_state();
        };
        if !parallel {
            tile((0, m, 0, n));
            return;
        }
        let tiles: Vec<_> = (0..m)
            .step_by(TILE_ROWS)
            .flat_map(|r0| {
                (0..n)
                    .step_by(TILE_COLS)
                    .map(move |j0| (r0, TILE_ROWS.min(m - r0), j0, TILE_COLS.min(n - j0)))
            })
            .collect();
        tiles.into_par_iter().for_each(tile);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(
        (m, n, k): (usize, usize, usize),
        a: &[f32],
        ta: bool,
        b: &[f32],
        tb: bool,
    ) -> Vec<f64> {
        let at = |i: usize, p: usize| if ta { a[p * m + i] } else { a[i * k + p] };
        let bt = |p: usize, j: usize| if tb { b[j * k + p] } else { b[p * n + j] };
        let mut c = vec![0.0f64; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k)
                    .map(|p| f64::from(at(i, p)) * f64::from(bt(p, j)))
                    .sum();
            }
        }
        c
    }

    /// Every library, every transpose, accumulate and overwrite (a NaN in `c` ignored), at
    /// shapes that are not multiples of the tiles, sequential and parallel, against an f64
    /// triple loop; a parallel GEMM gives the same bits on 1 and 3 threads.
    #[test]
    fn every_library_matches_a_triple_loop() {
        for &lib in GemmLib::available() {
            for (m, n, k) in [
                (1, 1, 1),
                (5, 7, 3),
                (130, 33, 257),
                (64, 256, 23),
                (1030, 260, 9),
            ] {
                for (ta, tb) in [(false, false), (false, true), (true, false), (true, true)] {
                    let a: Vec<f32> = (0..m * k)
                        .map(|i| ((i * 7) % 11) as f32 * 0.1 - 0.5)
                        .collect();
                    let b: Vec<f32> = (0..k * n)
                        .map(|i| ((i * 5) % 13) as f32 * 0.1 - 0.6)
                        .collect();
                    let want = naive((m, n, k), &a, ta, &b, tb);
                    let mut seq = vec![f32::NAN; m * n];
                    gemm(lib, &mut seq, (m, n, k), false, &a, ta, &b, tb, false);
                    let mut par = vec![1.0f32; m * n];
                    gemm(lib, &mut par, (m, n, k), true, &a, ta, &b, tb, true);
                    for i in 0..m * n {
                        let tol = 1e-4 * (1.0 + want[i].abs());
                        assert!(
                            (f64::from(seq[i]) - want[i]).abs() < tol
                                && (f64::from(par[i]) - 1.0 - want[i]).abs() < tol,
                            "{lib:?} {m}x{n}x{k} ta={ta} tb={tb} at {i}: {} / {} vs {}",
                            seq[i],
                            par[i],
                            want[i]
                        );
                    }
                    let in_pool = |threads: usize| {
                        let pool = rayon::ThreadPoolBuilder::new()
                            .num_threads(threads)
                            .build()
                            .unwrap();
                        let mut c = vec![0.0f32; m * n];
                        pool.install(|| gemm(lib, &mut c, (m, n, k), false, &a, ta, &b, tb, true));
                        c
                    };
                    assert!(
                        in_pool(1) == in_pool(3),
                        "{lib:?} {m}x{n}x{k}: a parallel GEMM's bits depend on the thread count"
                    );
                }
            }
        }
    }

    /// What faer's x86 GEMM kernels compute for each element of `c` at every SIMD level
    /// (AVX2 and AVX-512 run the microkernels of one generator, `private-gemm-x86`): per block
    /// of 512 along k, a fused multiply-add chain in index order from zero, then added to `c`
    /// (the first block overwrites `c` unless accumulating).
    fn fma_chain(
        (m, n, k): (usize, usize, usize),
        c: &mut [f32],
        accumulate: bool,
        a: &[f32],
        ta: bool,
        b: &[f32],
        tb: bool,
    ) {
        let at = |i: usize, p: usize| if ta { a[p * m + i] } else { a[i * k + p] };
        let bt = |p: usize, j: usize| if tb { b[j * k + p] } else { b[p * n + j] };
        for i in 0..m {
            for j in 0..n {
                for (block, k0) in (0..k).step_by(512).enumerate() {
                    let acc =
                        (k0..k.min(k0 + 512)).fold(0.0f32, |s, p| at(i, p).mul_add(bt(p, j), s));
                    let cij = &mut c[i * n + j];
                    *cij = if block == 0 && !accumulate {
                        acc
                    } else {
                        acc + *cij
                    };
                }
            }
        }
    }

    /// faer's GEMM on an x86-64 CPU with AVX2 and FMA gives the bits of [`fma_chain`] — on a
    /// CPU with AVX-512 too, whose wider kernels faer picks at run time — for shapes that reach
    /// its tiled kernels (m, n, k ≥ 2, m·n·k > 16³; smaller products and matrix × vector run
    /// pulp's and nano-gemm's AVX2 code on every such CPU, their AVX-512 paths being cargo
    /// features this build leaves off), every transpose, k beyond one 512-deep block,
    /// sequential and parallel. So the CPU backend's GEMM does not depend on the SIMD level.
    #[test]
    fn faer_is_the_same_fma_chain_at_every_simd_level() {
        #[cfg(target_arch = "x86_64")]
        let fma = std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma");
        #[cfg(not(target_arch = "x86_64"))]
        let fma = false;
        if !fma {
            crate::engine::testing::skip("faer's GEMM without x86 AVX2 + FMA runs other kernels");
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if !std::arch::is_x86_feature_detected!("avx512f") {
            crate::engine::testing::skip(
                "no AVX-512 on this CPU: faer's AVX2 kernels checked, not its AVX-512 ones",
            );
        }
        let mut case = 0u64;
        for (m, n, k) in [
            (130, 33, 257),
            (64, 256, 23),
            (1030, 260, 9),
            (37, 70, 1100),
            (2, 97, 600),
            (256, 256, 256),
        ] {
            for (ta, tb) in [(false, false), (false, true), (true, false), (true, true)] {
                for (accumulate, parallel) in [(false, false), (true, true)] {
                    case += 3;
                    let a = crate::engine::testing::uniform(case, m * k, -1.0, 1.0);
                    let b = crate::engine::testing::uniform(case + 1, k * n, -1.0, 1.0);
                    let c0 = crate::engine::testing::uniform(case + 2, m * n, -1.0, 1.0);
                    let mut want = c0.clone();
                    fma_chain((m, n, k), &mut want, accumulate, &a, ta, &b, tb);
                    let mut got = if accumulate {
                        c0
                    } else {
                        vec![f32::NAN; m * n]
                    };
                    let shape = (m, n, k);
                    gemm(
                        GemmLib::Faer,
                        &mut got,
                        shape,
                        accumulate,
                        &a,
                        ta,
                        &b,
                        tb,
                        parallel,
                    );
                    assert!(
                        got.iter()
                            .zip(&want)
                            .all(|(x, y)| x.to_bits() == y.to_bits()),
                        "{m}x{n}x{k} ta={ta} tb={tb} accumulate={accumulate}: not the fma chain"
                    );
                }
            }
        }
    }

    #[test]
    fn libraries_by_name() {
        assert_eq!(GemmLib::parse("faer").unwrap(), GemmLib::Faer);
        let err = GemmLib::parse("blis").unwrap_err().to_string();
        assert!(err.contains("unknown GEMM library `blis`"), "{err}");
        for lib in [GemmLib::OpenBlas, GemmLib::Mkl] {
            if !GemmLib::available().contains(&lib) {
                let err = GemmLib::parse(lib.name()).unwrap_err().to_string();
                assert!(err.contains(&format!("--features {}", lib.name())), "{err}");
            }
        }
    }
}
