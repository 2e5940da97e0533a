//! Parallel reductions whose result does not depend on thread scheduling or thread count.
//!
//! rayon's `fold`/`reduce`/`sum` split work adaptively (work stealing), so which items end up
//! in which partial, and the order the partials meet, change with the load of the machine;
//! float addition is not associative, so the last bits of a result — and, after many
//! training steps, the whole run — changed with it. Here the items `0..len` are cut into a
//! fixed number of contiguous chunks that depends on `len` only, each chunk is folded
//! sequentially in index order, and the caller combines the partials in chunk order.

use rayon::prelude::*;

/// Most partials one reduction makes (enough to keep 16–32 cores busy; each partial of a
/// scatter-style reduction is one accumulator, so more would cost memory).
pub const MAX_CHUNKS: usize = 32;

/// The contiguous ranges `[start, end)` that `0..len` is cut into: at most [`MAX_CHUNKS`],
/// each at least `min_chunk` long (but the last), a function of `len` and `min_chunk` only.
pub fn chunks(len: usize, min_chunk: usize) -> Vec<(usize, usize)> {
    if len == 0 {
        return Vec::new();
    }
    let count = len.div_ceil(min_chunk.max(1)).clamp(1, MAX_CHUNKS);
    let size = len.div_ceil(count);
    (0..len.div_ceil(size))
        .map(|c| (c * size, ((c + 1) * size).min(len)))
        .collect()
}

/// Folds every chunk of [`chunks`]`(len, min_chunk)` in parallel — `fold(&mut acc, i)` for its
/// items `i` in increasing order, starting from `init()` — and returns the partials in chunk
/// order, for the caller to combine in that order.
pub fn ordered_fold<T, I, F>(len: usize, min_chunk: usize, init: I, fold: F) -> Vec<T>
where
    T: Send,
    I: Fn() -> T + Sync,
    F: Fn(&mut T, usize) + Sync,
{
    chunks(len, min_chunk)
        .into_par_iter()
        .map(|(start, end)| {
            let mut acc = init();
            for i in start..end {
                fold(&mut acc, i);
            }
            acc
        })
        .collect()
}

/// `Σ partials` in order (f64), for per-chunk or per-row sums collected in index order.
pub fn sum_in_order(partials: &[f64]) -> f64 {
    partials.iter().fold(0.0, |s, &x| s + x)
}

/// Adds every accumulator after the first into the first, in order; returns it.
pub fn add_in_order(mut partials: Vec<Vec<f32>>) -> Vec<f32> {
    let mut iter = partials.drain(..);
    let mut total = iter.next().unwrap_or_default();
    for p in iter {
        for (x, y) in total.iter_mut().zip(&p) {
            *x += y;
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_cover_the_range_once_and_in_order() {
        for (len, min) in [
            (1, 8),
            (7, 8),
            (8, 8),
            (9, 8),
            (1000, 8),
            (100_000, 1),
            (33, 1),
        ] {
            let c = chunks(len, min);
            assert!(c.len() <= MAX_CHUNKS, "{len} {min}: {}", c.len());
            assert_eq!(c[0].0, 0);
            assert_eq!(c.last().unwrap().1, len);
            for w in c.windows(2) {
                assert_eq!(w[0].1, w[1].0);
                assert!(w[0].1 > w[0].0);
            }
        }
        assert!(chunks(0, 8).is_empty());
    }

    /// The same sum, bit for bit, from pools of 1, 2 and 3 threads (a scheduling-dependent
    /// reduction of these magnitudes differs in the last bits between such runs).
    #[test]
    fn ordered_fold_is_independent_of_the_pool() {
        let xs: Vec<f64> = (0..100_003u32)
            .map(|i| ((i as f64) * 0.618_033_988_7).fract() * 10f64.powi((i % 13) as i32 - 6))
            .collect();
        let sum = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    let p = ordered_fold(xs.len(), 64, || 0.0f64, |s, i| *s += xs[i]);
                    sum_in_order(&p)
                })
        };
        let one = sum(1);
        assert_eq!(one.to_bits(), sum(2).to_bits());
        assert_eq!(one.to_bits(), sum(3).to_bits());
        let sequential: f64 = chunks(xs.len(), 64)
            .iter()
            .map(|&(a, b)| xs[a..b].iter().fold(0.0, |s, &x| s + x))
            .fold(0.0, |s, x| s + x);
        assert_eq!(one.to_bits(), sequential.to_bits());
    }
}
