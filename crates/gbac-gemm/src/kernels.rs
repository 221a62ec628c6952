//! The micro-kernels: one `MR x NR` tile of `C` from a packed `A` panel (`kc x MR`) and a
//! packed `B` panel (`kc x NR`). Every kernel computes each element as
//! `fma(a[kc-1], b[kc-1], ... fma(a[1], b[1], a[0] * b[0]))` and then writes it, or adds it to
//! `C`, so they all give the same bits.

use std::sync::OnceLock;

/// A micro-kernel's instruction set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Isa {
    /// AVX-512F: a `12 x 32` tile in 24 of the 32 zmm registers.
    Avx512,
    /// AVX2 + FMA: a `6 x 16` tile in 12 of the 16 ymm registers (BLIS's Haswell shape).
    Avx2,
    /// Portable Rust with `f32::mul_add`: a `4 x 8` tile; slow, for CPUs without the others.
    Portable,
}

impl Isa {
    /// The widest kernel this CPU runs (detected once, at the first call).
    ///
    /// ```
    /// assert!(gbac_gemm::Isa::detect().available());
    /// ```
    pub fn detect() -> Self {
        static DETECTED: OnceLock<Isa> = OnceLock::new();
        *DETECTED.get_or_init(|| {
            [Isa::Avx512, Isa::Avx2]
                .into_iter()
                .find(|isa| isa.available())
                .unwrap_or(Isa::Portable)
        })
    }

    /// Whether this CPU runs the kernel.
    ///
    /// ```
    /// assert!(gbac_gemm::Isa::Portable.available());
    /// ```
    pub fn available(self) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// Every kernel this CPU runs, widest first.
    ///
    /// ```
    /// assert_eq!(gbac_gemm::Isa::all_available().last(), Some(&gbac_gemm::Isa::Portable));
    /// ```
    pub fn all_available() -> Vec<Isa> {
        [Isa::Avx512, Isa::Avx2, Isa::Portable]
            .into_iter()
            .filter(|isa| isa.available())
            .collect()
    }

    /// The tile `(MR, NR)`.
    ///
    /// ```
    /// assert_eq!(gbac_gemm::Isa::Avx2.tile(), (6, 16));
    /// ```
    pub fn tile(self) -> (usize, usize) {
        match self {
            Isa::Avx512 => (12, 32),
            Isa::Avx2 => (6, 16),
            Isa::Portable => (4, 8),
        }
    }
}

/// One tile: `C[..rows, ..cols] (+)= A_panel B_panel`, `load` adding to `C`. Element
/// `(r, p)` of the `A` panel is at `a + r * a_lane + p * a_depth`, element `(p, q)` of the `B`
/// panel at `b + p * b_depth + q` (a packed panel has `a_lane` 1, `a_depth` MR, `b_depth`
/// NR).
///
/// The kernel of `rows` rows runs (an edge tile is no padded full one), so the `A` panel
/// needs only those rows.
///
/// # Safety
/// The panels hold `rows` rows of `A` and `NR` columns of `B` for `kc` depths at those
/// offsets, `c`
/// points to a row-major block of at least `rows x cols` elements `ldc` apart that nobody
/// else touches, `rows <= MR`, `cols <= NR`, and the CPU has `isa`.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn tile(
    isa: Isa,
    kc: usize,
    a: *const f32,
    a_lane: isize,
    a_depth: isize,
    b: *const f32,
    b_depth: isize,
    c: *mut f32,
    ldc: usize,
    rows: usize,
    cols: usize,
    load: bool,
) {
    debug_assert!(rows <= isa.tile().0 && cols <= isa.tile().1);
    /// The kernel of `rows` rows.
    macro_rules! by_rows {
        ($kernel:ident, $($mr:literal)+) => {
            match rows {
                // SAFETY: the caller guarantees the pointers' extents and the CPU's features.
                $($mr => unsafe {
                    x86::$kernel::<$mr>(kc, a, a_lane, a_depth, b, b_depth, c, ldc, rows, cols, load)
                },)+
                _ => unreachable!("gbac-gemm: a tile of {rows} rows"),
            }
        };
    }
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => by_rows!(avx512, 1 2 3 4 5 6 7 8 9 10 11 12),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => by_rows!(avx2, 1 2 3 4 5 6),
        // SAFETY: as above.
        _ => unsafe { portable(kc, a, a_lane, a_depth, b, b_depth, c, ldc, rows, cols, load) },
    }
}

/// The portable kernel, `4 x 8`.
///
/// # Safety
/// As [`tile`]'s.
#[allow(clippy::too_many_arguments)]
unsafe fn portable(
    kc: usize,
    a: *const f32,
    a_lane: isize,
    a_depth: isize,
    b: *const f32,
    b_depth: isize,
    c: *mut f32,
    ldc: usize,
    rows: usize,
    cols: usize,
    load: bool,
) {
    const MR: usize = 4;
    const NR: usize = 8;
    let mut acc = [[0.0f32; NR]; MR];
    for p in 0..kc as isize {
        for (r, row) in acc.iter_mut().enumerate() {
            // SAFETY: inside the panels (the caller's guarantee).
            let av = unsafe { *a.offset(r as isize * a_lane + p * a_depth) };
            for (q, x) in row.iter_mut().enumerate() {
                let bv = unsafe { *b.offset(p * b_depth + q as isize) };
                *x = av.mul_add(bv, *x);
            }
        }
    }
    for (r, row) in acc.iter().enumerate().take(rows) {
        for (q, &v) in row.iter().enumerate().take(cols) {
            // SAFETY: (r, q) is inside the caller's block.
            unsafe {
                let p = c.add(r * ldc + q);
                *p = if load { *p + v } else { v };
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    /// A register-blocked kernel of `MR` rows (a const parameter: edge tiles run the kernel
    /// of their own height rather than a padded full one) and `$nv` vectors of `$lanes`
    /// floats.
    macro_rules! simd_kernel {
        ($name:ident, $feature:literal, $nv:literal, $lanes:literal, $vec:ty,
         $zero:path, $load:path, $set1:path, $fma:path, $add:path, $store:path) => {
            /// # Safety
            /// As `kernels::tile`'s, with this kernel's tile.
            #[target_feature(enable = $feature)]
            #[allow(clippy::too_many_arguments)]
            pub(super) unsafe fn $name<const MR: usize>(
                kc: usize,
                a: *const f32,
                a_lane: isize,
                a_depth: isize,
                b: *const f32,
                b_depth: isize,
                c: *mut f32,
                ldc: usize,
                rows: usize,
                cols: usize,
                load: bool,
            ) {
                const NR: usize = $nv * $lanes;
                /// One depth: `acc += a[.., p] b[p, ..]`, `A`'s rows `a_lane` apart.
                #[target_feature(enable = $feature)]
                #[inline]
                unsafe fn depth<const MR: usize>(
                    acc: &mut [[$vec; $nv]; MR],
                    a: *const f32,
                    a_lane: isize,
                    b: *const f32,
                ) {
                    let mut bv: [$vec; $nv] = [$zero(); $nv];
                    for (v, x) in bv.iter_mut().enumerate() {
                        // SAFETY: the panel holds NR contiguous floats per depth.
                        *x = unsafe { $load(b.add(v * $lanes)) };
                    }
                    for (r, row) in acc.iter_mut().enumerate() {
                        // SAFETY: the panel holds MR rows per depth, `a_lane` apart.
                        let av = $set1(unsafe { *a.offset(r as isize * a_lane) });
                        for (x, bx) in row.iter_mut().zip(&bv) {
                            *x = $fma(av, *bx, *x);
                        }
                    }
                }
                let mut acc: [[$vec; $nv]; MR] = [[$zero(); $nv]; MR];
                let (mut a, mut b) = (a, b);
                // SAFETY (both loops): kc depths along both panels, as the caller guarantees.
                if a_lane == 1 && a_depth == MR as isize && b_depth == NR as isize {
                    // Packed panels: constant offsets, four depths per iteration.
                    let mut p = 0;
                    while p + 4 <= kc {
                        unsafe {
                            depth(&mut acc, a, 1, b);
                            depth(&mut acc, a.add(MR), 1, b.add(NR));
                            depth(&mut acc, a.add(2 * MR), 1, b.add(2 * NR));
                            depth(&mut acc, a.add(3 * MR), 1, b.add(3 * NR));
                            a = a.add(4 * MR);
                            b = b.add(4 * NR);
                        }
                        p += 4;
                    }
                    while p < kc {
                        unsafe {
                            depth(&mut acc, a, 1, b);
                            a = a.add(MR);
                            b = b.add(NR);
                        }
                        p += 1;
                    }
                } else {
                    for _ in 0..kc {
                        unsafe {
                            depth(&mut acc, a, a_lane, b);
                            a = a.offset(a_depth);
                            b = b.offset(b_depth);
                        }
                    }
                }
                debug_assert_eq!(rows, MR);
                if cols == NR {
                    for (r, row) in acc.iter().enumerate() {
                        for (v, x) in row.iter().enumerate() {
                            // SAFETY: a full tile lies in the caller's block.
                            unsafe {
                                let p = c.add(r * ldc + v * $lanes);
                                let y = if load { $add($load(p), *x) } else { *x };
                                $store(p, y);
                            }
                        }
                    }
                } else {
                    let mut tmp = [[0.0f32; NR]; MR];
                    for (t, row) in tmp.iter_mut().zip(&acc) {
                        for (v, x) in row.iter().enumerate() {
                            // SAFETY: inside `tmp`'s row.
                            unsafe { $store(t.as_mut_ptr().add(v * $lanes), *x) };
                        }
                    }
                    for r in 0..rows {
                        for q in 0..cols {
                            let v = tmp[r][q];
                            // SAFETY: (r, q) is inside the caller's block.
                            unsafe {
                                let p = c.add(r * ldc + q);
                                *p = if load { *p + v } else { v };
                            }
                        }
                    }
                }
            }
        };
    }

    simd_kernel!(
        avx2,
        "avx2,fma",
        2,
        8,
        __m256,
        _mm256_setzero_ps,
        _mm256_loadu_ps,
        _mm256_set1_ps,
        _mm256_fmadd_ps,
        _mm256_add_ps,
        _mm256_storeu_ps
    );

    simd_kernel!(
        avx512,
        "avx512f",
        2,
        16,
        __m512,
        _mm512_setzero_ps,
        _mm512_loadu_ps,
        _mm512_set1_ps,
        _mm512_fmadd_ps,
        _mm512_add_ps,
        _mm512_storeu_ps
    );
}
