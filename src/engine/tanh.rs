//! tanh for the CPU backend's tanh layers: a 13/6-degree odd rational interpolant on
//! [−9, 9] (the one of Eigen's `generic_fast_tanh_float` and tract's `tanh_f32`), clamped to
//! [−1, 1], ±1 outside, x itself for |x| < 4e-4. Branch-free, so a loop over a slice
//! vectorises; libm's `tanhf` (through `expm1f`) is a call per element and was 51% of an SFM
//! [64, 64] epoch's samples and most of C-AIRL's relabelling (`perf`, before this function). Relative
//! error ≤ 3.4 f32 epsilons against f64's tanh on a dense grid of [−12, 12] (the test below
//! bounds it at 4). The WGSL kernels keep the shading language's `tanh`.

/// Numerator coefficients α₁ … α₁₃ of x·p(x²), lowest first.
const ALPHA: [f32; 7] = [
    4.893_524_6e-3,
    6.372_619_3e-4,
    1.485_722_4e-5,
    5.122_297e-8,
    -8.604_672e-11,
    2.000_188e-13,
    -2.760_768_5e-16,
];
/// Denominator coefficients β₀ … β₆ of q(x²), lowest first.
const BETA: [f32; 4] = [4.893_525e-3, 2.268_434_6e-3, 1.185_347_1e-4, 1.198_258_4e-6];
/// |x| beyond which tanh(x) rounds to ±1 in f32.
const CLAMP: f32 = 9.0;
/// |x| below which tanh(x) = x to f32 precision (x³/3 < half an ulp of x).
const TINY: f32 = 4e-4;

/// tanh(x) in f32 (NaN stays NaN).
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    let c = x.clamp(-CLAMP, CLAMP);
    let x2 = c * c;
    let mut p = ALPHA[6];
    for &a in ALPHA[..6].iter().rev() {
        p = p * x2 + a;
    }
    let mut q = BETA[3];
    for &b in BETA[..3].iter().rev() {
        q = q * x2 + b;
    }
    // the interpolant overshoots 1 by an ulp near the clamp
    let r = (c * p / q).clamp(-1.0, 1.0);
    if x.abs() < TINY {
        x
    } else {
        r
    }
}

/// `ys[i] = tanh(ys[i])` over a slice.
pub fn tanh_in_place(ys: &mut [f32]) {
    ys.iter_mut().for_each(|v| *v = tanh(*v));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Largest |tanh(x) − tanh_f64(x)| measured in units of f32 epsilon at the result's
    /// scale (max(|tanh x|, TINY)) over a dense grid of [−12, 12].
    #[test]
    fn within_a_few_ulp_of_the_true_tanh() {
        let mut worst = 0.0f64;
        let n = 2_000_000;
        for i in 0..=n {
            let x = -12.0 + 24.0 * i as f64 / n as f64;
            let x = x as f32;
            let exact = (x as f64).tanh();
            let err =
                (tanh(x) as f64 - exact).abs() / (exact.abs().max(1e-30) * f32::EPSILON as f64);
            worst = worst.max(err);
        }
        assert!(worst < 4.0, "worst error {worst} ulp");
    }

    #[test]
    fn odd_saturating_and_exact_near_zero() {
        for x in [1e-8f32, 1e-5, 3.9e-4, 0.1, 0.5, 1.0, 3.0, 8.9, 9.5, 100.0] {
            assert_eq!(tanh(-x), -tanh(x), "odd at {x}");
        }
        assert_eq!(tanh(0.0), 0.0);
        assert_eq!(tanh(1e-6), 1e-6);
        assert_eq!(tanh(50.0), 1.0);
        assert_eq!(tanh(f32::INFINITY), 1.0);
        assert_eq!(tanh(f32::NEG_INFINITY), -1.0);
        assert!(tanh(f32::NAN).is_nan());
        // never leaves [−1, 1], so 1 − y² (the backward) stays ≥ 0
        for i in 0..100_000 {
            let y = tanh(i as f32 * 1e-4);
            assert!((0.0..=1.0).contains(&y), "{y}");
        }
    }
}
