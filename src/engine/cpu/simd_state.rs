//! Clearing the upper halves of the AVX registers after faer's AVX-512 GEMM kernels.
//!
//! faer's microkernels return with the upper bits of the ymm/zmm registers "dirty". On the
//! Xeon this project runs on, every later *legacy-SSE* instruction on that thread then pays a
//! false-dependency penalty: scalar Rust code (activations, the policy head, `ln`/`exp`)
//! measured 40–60× slower (3072 `ln`+`exp` pairs: 850 µs dirty vs 16 µs clean). `vzeroupper`
//! after each GEMM restores full speed. It must run on every thread that ran a kernel, so a
//! parallel GEMM is followed by a broadcast over the pool.

use faer::Par;

/// `vzeroupper` on this thread, when the CPU has AVX (a no-op elsewhere).
#[inline(always)]
pub fn clear_upper_state() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: AVX is present (checked above); vzeroupper only zeroes bits 128.. of the
        // vector registers, which no live value of the caller holds across this call.
        unsafe { std::arch::x86_64::_mm256_zeroupper() }
    }
}

/// After a GEMM run with `par`: clears this thread, and for a parallel run every thread of
/// the current rayon pool.
pub fn after_gemm(par: Par) {
    match par {
        Par::Seq => clear_upper_state(),
        _ => {
            rayon::broadcast(|_| clear_upper_state());
            clear_upper_state();
        }
    }
}
