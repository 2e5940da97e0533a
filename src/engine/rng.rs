//! Counter-based random numbers shared bit-for-bit by the CPU backend and the WGSL kernels.
//!
//! A draw is a pure function of `(seed, counter, index)`: the `pcg3d` hash of Jarzynski &
//! Olano, "Hash Functions for GPU Rendering" (JCGT 2020), on three 32-bit words, so the GPU
//! needs neither 64-bit integers nor state. The integer bits are identical on every backend;
//! the normal draw goes through `ln`, `sqrt` and `cos` (on the CPU those of [`super::vmath`]),
//! which agree to a few ulps across backends (tests use `TOL_RNG`). Same code in
//! `shaders/rng.wgsl`.

/// The `pcg3d` hash: three 32-bit words in, three well-mixed words out.
#[inline(always)]
pub fn pcg3d(mut x: u32, mut y: u32, mut z: u32) -> (u32, u32, u32) {
    x = x.wrapping_mul(1664525).wrapping_add(1013904223);
    y = y.wrapping_mul(1664525).wrapping_add(1013904223);
    z = z.wrapping_mul(1664525).wrapping_add(1013904223);
    x = x.wrapping_add(y.wrapping_mul(z));
    y = y.wrapping_add(z.wrapping_mul(x));
    z = z.wrapping_add(x.wrapping_mul(y));
    x ^= x >> 16;
    y ^= y >> 16;
    z ^= z >> 16;
    x = x.wrapping_add(y.wrapping_mul(z));
    y = y.wrapping_add(z.wrapping_mul(x));
    z = z.wrapping_add(x.wrapping_mul(y));
    (x, y, z)
}

/// Two uniforms from one hash: `u1 ∈ (0, 1]` (safe for `ln`) and `u2 ∈ [0, 1)`, 24 bits each.
#[inline(always)]
pub fn uniform_pair(seed: u32, counter: u32, index: u32) -> (f32, f32) {
    let (a, b, _) = pcg3d(seed, counter, index);
    let scale = 1.0 / 16_777_216.0;
    (((a >> 8) + 1) as f32 * scale, (b >> 8) as f32 * scale)
}

/// A standard normal draw by Box–Muller: `sqrt(−2 ln u1) · cos(2π u2)` (the branch-free `ln`
/// and `cos` of [`super::vmath`], so that a loop of draws vectorises).
#[inline(always)]
pub fn normal(seed: u32, counter: u32, index: u32) -> f32 {
    let (u1, u2) = uniform_pair(seed, counter, index);
    (-2.0 * super::vmath::ln(u1)).sqrt() * super::vmath::cos_2pi(u2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_draws_have_unit_moments() {
        let n = 200_000u32;
        let (mut s, mut s2) = (0.0f64, 0.0f64);
        for i in 0..n {
            let v = normal(7, 3, i) as f64;
            s += v;
            s2 += v * v;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "var {var}");
    }

    #[test]
    fn draws_depend_on_every_word() {
        let base = normal(1, 2, 3);
        assert_ne!(base, normal(2, 2, 3));
        assert_ne!(base, normal(1, 3, 3));
        assert_ne!(base, normal(1, 2, 4));
        assert_eq!(base, normal(1, 2, 3));
    }
}
