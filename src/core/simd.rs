//! One CPU detail of numeric loops that follow wide-vector library code.
//!
//! faer's GEMM and Cholesky run AVX-512 code chosen at run time, while this crate is compiled
//! for baseline x86-64. On this project's Xeon, a scalar loop that runs on a thread whose vector
//! registers were left with dirty upper halves is slowed down badly: the kernel ridge's RBF loop
//! spent about 140 ns in each call of glibc's `exp`, against 5 ns for the same calls in a fresh
//! process, and `vzeroupper` at the start of each column brought its fit from 35 s to 26 s on a
//! paper-sized fold (`bedpose bench baselines --full --models kernel_ridge`). The instruction
//! changes no value that the program computes. The ConvNet kernels and KNN showed no such
//! difference (their loops after a GEMM are SIMD code or memory copies), so they do not call it.

/// Clear the upper halves of the vector registers (`vzeroupper`) where the CPU has AVX; a
/// no-op elsewhere. Call it after a wide-vector library call and before scalar or SSE loops.
#[inline]
pub fn clear_upper_state() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX (checked above), so the instruction exists; it changes only
        // the registers that `clobber_abi("C")` declares clobbered, so the compiler keeps no
        // value in them across it.
        unsafe { std::arch::asm!("vzeroupper", clobber_abi("C")) };
    }
}
