//! Branch-free f32 `ln`, `exp` and `cos(2π·)` for the CPU backend's per-element loops (the
//! policy head and the normal draws): Cephes' polynomials (S. Moshier's `logf`, `expf`,
//! `sinf`/`cosf`) with their range reductions written as selects and bit operations, so that
//! a loop over a slice vectorises where libm's `logf`/`expf`/`cosf` are a call per element
//! (≈ 6% of a quick SAC update's samples, `perf`). Plain multiplies and adds, no fused
//! multiply-add: the same bits at every SIMD level the loop is compiled for. Accuracy (tests
//! below, against f64): `ln` and `exp` within 2 f32 epsilons relative, `cos_2pi` within
//! 2e−7 absolute. The WGSL kernels keep the shading language's `log`, `exp` and `cos`.

/// `ln 2` split for an exact range reduction: `LN2_HI` has few significant bits, so `n·LN2_HI`
/// is exact for the exponents of f32.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
const LOG2E: f32 = std::f32::consts::LOG2_E;
/// `1.5 · 2²³`: `(x + ROUND) − ROUND` is `x` rounded to the nearest integer for |x| < 2²²,
/// the rounding mode's own round-half-even, with no call and no branch.
const ROUND: f32 = 12_582_912.0;

/// `x` rounded to the nearest integer (|x| < 2²²).
#[inline(always)]
fn round_nearest(x: f32) -> f32 {
    (x + ROUND) - ROUND
}

/// `ln x` for positive normal `x` (0, subnormals, infinities and NaN are outside its domain).
#[inline(always)]
pub fn ln(x: f32) -> f32 {
    let bits = x.to_bits();
    // x = m · 2^e with m ∈ [0.5, 1)
    let e = ((bits >> 23) & 0xff) as i32 - 126;
    let m = f32::from_bits((bits & 0x807f_ffff) | 0x3f00_0000);
    // m below √½: use 2m − 1 and e − 1, so that the polynomial's argument is in [√½ − 1, √2 − 1)
    let low = m < std::f32::consts::FRAC_1_SQRT_2;
    let e = (e - low as i32) as f32;
    let f = if low { m + m - 1.0 } else { m - 1.0 };
    let z = f * f;
    let mut p = 7.037_683_6e-2f32;
    for c in [
        -1.151_461e-1,
        1.167_699_9e-1,
        -1.242_014_1e-1,
        1.424_932_3e-1,
        -1.666_805_8e-1,
        2.000_071_4e-1,
        -2.499_999_4e-1,
        3.333_333e-1,
    ] {
        p = p * f + c;
    }
    let y = p * f * z + e * LN2_LO - 0.5 * z;
    f + y + e * LN2_HI
}

/// `eˣ`, for `x` in [−87, 88] (outside it the result is clamped to `e^−87` or `e^88`).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let n = round_nearest(x * LOG2E);
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let z = r * r;
    let mut p = 1.987_569_1e-4f32;
    for c in [
        1.398_2e-3,
        8.333_452e-3,
        4.166_579_6e-2,
        1.666_666_5e-1,
        0.5,
    ] {
        p = p * r + c;
    }
    let y = p * z + r + 1.0;
    // 2ⁿ from its exponent bits (n ∈ [−126, 127] after the clamp)
    let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
    y * scale
}

/// `cos(2π u)` for `u` in [0, 1) (the Box–Muller angle of a uniform draw), reduced exactly
/// to an angle in [0, π/4] and Cephes' `sinf` or `cosf` polynomial there.
#[inline(always)]
pub fn cos_2pi(u: f32) -> f32 {
    // cos(2πu) = cos(2π|x|), |x| ∈ [0, ½]; each step below is exact (Sterbenz)
    let y = (u - round_nearest(u)).abs();
    // cos(2πy) = −cos(2π(½ − y)): z ∈ [0, ¼]
    let flip = y > 0.25;
    let z = if flip { 0.5 - y } else { y };
    // cos(2πz) = sin(2π(¼ − z)): w ∈ [0, ⅛], the angle 2πw ∈ [0, π/4]
    let use_sin = z > 0.125;
    let w = if use_sin { 0.25 - z } else { z };
    let t = std::f32::consts::TAU * w;
    let t2 = t * t;
    let sin = ((-1.951_529_6e-4 * t2 + 8.332_161e-3) * t2 - 1.666_665_5e-1) * t2 * t + t;
    let cos =
        ((2.443_315_7e-5 * t2 - 1.388_731_6e-3) * t2 + 4.166_664_6e-2) * t2 * t2 - 0.5 * t2 + 1.0;
    let v = if use_sin { sin } else { cos };
    if flip {
        -v
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative error in units of f32 epsilon at the true value's scale.
    fn eps_error(got: f32, want: f64) -> f64 {
        ((got as f64 - want) / want.abs()).abs() / f32::EPSILON as f64
    }

    #[test]
    fn ln_is_within_two_epsilons() {
        let mut worst = (0.0, 0.0f32);
        // every 997th float from 1e−30 to 1e30, and [2⁻²⁴, 1] densely (the draws' u₁)
        let (lo, hi) = (1e-30f32.to_bits(), 1e30f32.to_bits());
        let dense = (1..=(1u32 << 24))
            .step_by(7)
            .map(|k| k as f32 / 16_777_216.0);
        for x in (lo..hi).step_by(997).map(f32::from_bits).chain(dense) {
            let want = (x as f64).ln();
            if want == 0.0 {
                assert_eq!(ln(x), 0.0);
                continue;
            }
            let e = eps_error(ln(x), want);
            if e > worst.0 {
                worst = (e, x);
            }
        }
        assert!(worst.0 <= 2.0, "ln: {} epsilons at {}", worst.0, worst.1);
    }

    #[test]
    fn exp_is_within_two_epsilons() {
        let mut worst = (0.0, 0.0f32);
        for k in -870_000..=880_000 {
            let x = k as f32 * 1e-4;
            let e = eps_error(exp(x), (x as f64).exp());
            if e > worst.0 {
                worst = (e, x);
            }
        }
        assert!(worst.0 <= 2.0, "exp: {} epsilons at {}", worst.0, worst.1);
        assert_eq!(exp(0.0), 1.0);
        // clamped outside [−87, 88], never inf or 0
        assert_eq!(exp(-200.0), exp(-87.0));
        assert_eq!(exp(200.0), exp(88.0));
        assert!(exp(88.0).is_finite() && exp(-87.0) > 0.0);
    }

    #[test]
    fn cos_2pi_is_within_2e7_of_the_true_cosine() {
        let mut worst = (0.0, 0.0f32);
        // every value a 24-bit uniform takes
        for k in 0..(1u32 << 24) {
            let u = k as f32 / 16_777_216.0;
            let want = (std::f64::consts::TAU * u as f64).cos();
            let e = (cos_2pi(u) as f64 - want).abs();
            if e > worst.0 {
                worst = (e, u);
            }
        }
        assert!(worst.0 <= 2e-7, "cos_2pi: {} at u = {}", worst.0, worst.1);
        assert_eq!(cos_2pi(0.0), 1.0);
        assert_eq!(cos_2pi(0.5), -1.0);
    }
}
