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

#[cfg(test)]
mod tests {
    use super::clear_upper_state;

    /// Values live in vector registers across the call (an AVX2 loop that calls it on every
    /// iteration) come out as they would without it: the `clobber_abi` declaration is what makes
    /// the compiler keep them elsewhere.
    #[test]
    fn leaves_the_values_of_the_program_intact() {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn wide(x: &[f32], reset: bool) -> Vec<f32> {
            let mut acc = [0f32; 8];
            let mut out = Vec::with_capacity(x.len());
            for chunk in x.chunks_exact(8) {
                for (a, v) in acc.iter_mut().zip(chunk) {
                    *a = a.mul_add(0.5, *v);
                }
                if reset {
                    clear_upper_state();
                }
                out.extend_from_slice(&acc);
            }
            out
        }
        let x: Vec<f32> = (0..256).map(|i| (i as f32 * 0.731).sin()).collect();
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has the features `wide` is compiled for.
            let (plain, reset) = unsafe { (wide(&x, false), wide(&x, true)) };
            assert_eq!(plain, reset);
            assert!(plain.iter().any(|v| *v != 0.0));
        }
        clear_upper_state();
    }
}
