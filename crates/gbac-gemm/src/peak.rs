//! The CPU's physical fp32 roof: independent fused multiply-add chains in registers on the
//! widest vectors the CPU has (AVX-512, else AVX2 + FMA), one thread per core. What a GEMM
//! or a model reaches is best read as a fraction of this, not of another library's matmul.
//!
//! ```no_run
//! if let Some(peak) = gbac_gemm::peak::fma_peak(2) {
//!     println!("{peak:.0} GFLOP/s on two threads");
//! }
//! ```

use std::hint::black_box;
use std::time::Instant;

#[cfg(target_arch = "x86_64")]
mod chains {
    use std::arch::x86_64::*;

    /// 12 independent chains of 8-wide FMAs.
    #[target_feature(enable = "avx2,fma")]
    pub fn avx2(iters: u64) -> f32 {
        let m = _mm256_set1_ps(0.999_999);
        let a = _mm256_set1_ps(1e-7);
        let mut r = [_mm256_set1_ps(1.0); 12];
        for _ in 0..iters {
            for x in r.iter_mut() {
                *x = _mm256_fmadd_ps(*x, m, a);
            }
        }
        let mut o = [0.0f32; 8];
        let s = r
            .iter()
            .fold(_mm256_setzero_ps(), |s, x| _mm256_add_ps(s, *x));
        // SAFETY: `o` holds 8 floats.
        unsafe { _mm256_storeu_ps(o.as_mut_ptr(), s) };
        o.iter().sum()
    }

    /// 12 independent chains of 16-wide FMAs.
    #[target_feature(enable = "avx512f")]
    pub fn avx512(iters: u64) -> f32 {
        let m = _mm512_set1_ps(0.999_999);
        let a = _mm512_set1_ps(1e-7);
        let mut r = [_mm512_set1_ps(1.0); 12];
        for _ in 0..iters {
            for x in r.iter_mut() {
                *x = _mm512_fmadd_ps(*x, m, a);
            }
        }
        _mm512_reduce_add_ps(
            r.iter()
                .fold(_mm512_setzero_ps(), |s, x| _mm512_add_ps(s, *x)),
        )
    }
}

/// The fp32 FMA peak in GFLOP/s on `threads` threads at once (best of three rounds of about
/// a quarter of a second), or `None` on a CPU without AVX2 + FMA.
pub fn fma_peak(threads: usize) -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        let avx512 = is_x86_feature_detected!("avx512f");
        let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
        if !(avx512 || avx2) {
            return None;
        }
        let threads = threads.max(1);
        let lanes = if avx512 { 16 } else { 8 };
        let iters = 150_000_000u64;
        let mut best = 0.0f64;
        for _ in 0..3 {
            let t = Instant::now();
            std::thread::scope(|s| {
                for _ in 0..threads {
                    s.spawn(move || {
                        // SAFETY: the features were detected above.
                        black_box(unsafe {
                            if avx512 {
                                chains::avx512(black_box(iters))
                            } else {
                                chains::avx2(black_box(iters))
                            }
                        })
                    });
                }
            });
            let dt = t.elapsed().as_secs_f64();
            best = best.max((threads as u64 * iters * 12 * lanes * 2) as f64 / dt / 1e9);
        }
        Some(best)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (threads, black_box(()), Instant::now());
        None
    }
}
