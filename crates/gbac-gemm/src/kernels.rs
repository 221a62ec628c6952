//! The micro-kernels: one `MR x NR` tile of `C` from an `A` panel (`MR x kc`) and a `B`
//! panel (`kc x NR`), packed or read in place. Every kernel computes each element as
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

/// Where a panel's elements lie: element `(r, p)` (row or column `r`, depth `p`) at
/// `ptr + r * lane + p * depth`. A packed `A` panel has `lane` 1 and `depth` MR, a packed `B`
/// panel `lane` 1 and `depth` NR; a panel read in place has its operand's strides. `B`'s
/// columns are always contiguous (`lane` 1), as the kernels load them as vectors.
#[derive(Clone, Copy)]
pub(crate) struct Panel {
    pub ptr: *const f32,
    pub lane: isize,
    pub depth: isize,
}

/// One micro-kernel call: `C[..rows, ..cols] (+)= A_panel B_panel` over `kc` depths, `load`
/// adding to `C`. The kernel of `rows` rows runs (an edge tile is no padded full one), so the
/// `A` panel needs only those rows.
#[derive(Clone, Copy)]
pub(crate) struct Tile {
    pub kc: usize,
    pub a: Panel,
    pub b: Panel,
    /// `C`'s first element; rows `ldc` apart.
    pub c: *mut f32,
    pub ldc: usize,
    pub rows: usize,
    pub cols: usize,
    pub load: bool,
}

/// Runs one tile on `isa`'s kernel.
///
/// # Safety
/// The panels hold `t.rows` rows of `A` and `NR` columns of `B` (the ISA's tile) for `t.kc`
/// depths at their offsets, `t.c` points to a row-major block of at least `rows x cols`
/// elements `ldc` apart that nobody else touches, `rows <= MR`, `cols <= NR`, and the CPU has
/// `isa`.
pub(crate) unsafe fn tile(isa: Isa, t: &Tile) {
    debug_assert!(t.rows <= isa.tile().0 && t.cols <= isa.tile().1 && t.b.lane == 1);
    /// The kernel of `t.rows` rows.
    #[cfg(target_arch = "x86_64")]
    macro_rules! by_rows {
        ($kernel:ident, $($mr:literal)+) => {
            match t.rows {
                // SAFETY: the caller guarantees the pointers' extents and the CPU's features.
                $($mr => unsafe { x86::$kernel::<$mr>(t) },)+
                rows => unreachable!("gbac-gemm: a tile of {rows} rows"),
            }
        };
    }
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => by_rows!(avx512, 1 2 3 4 5 6 7 8 9 10 11 12),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => by_rows!(avx2, 1 2 3 4 5 6),
        // SAFETY: as above.
        _ => unsafe { portable(t) },
    }
}

/// Writes (or, with `t.load`, adds) the first `t.rows x t.cols` of `acc` to `C`.
///
/// # Safety
/// As [`tile`]'s for `t.c`.
#[inline(always)]
unsafe fn write_back<const NR: usize>(acc: &[[f32; NR]], t: &Tile) {
    for (r, row) in acc.iter().enumerate().take(t.rows) {
        for (q, &v) in row.iter().enumerate().take(t.cols) {
            // SAFETY: (r, q) is inside the caller's block.
            unsafe {
                let p = t.c.add(r * t.ldc + q);
                *p = if t.load { *p + v } else { v };
            }
        }
    }
}

/// The portable kernel, `4 x 8`.
///
/// # Safety
/// As [`tile`]'s.
unsafe fn portable(t: &Tile) {
    const MR: usize = 4;
    const NR: usize = 8;
    let mut acc = [[0.0f32; NR]; MR];
    for p in 0..t.kc as isize {
        for (r, row) in acc.iter_mut().enumerate().take(t.rows) {
            // SAFETY: inside the panels (the caller's guarantee).
            let av = unsafe { *t.a.ptr.offset(r as isize * t.a.lane + p * t.a.depth) };
            for (q, x) in row.iter_mut().enumerate() {
                let bv = unsafe { *t.b.ptr.offset(p * t.b.depth + q as isize) };
                *x = av.mul_add(bv, *x);
            }
        }
    }
    // SAFETY: as the caller guarantees.
    unsafe { write_back(&acc, t) };
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Tile;
    use std::arch::x86_64::*;

    /// A register-blocked kernel of `MR` rows (a const parameter: edge tiles run the kernel
    /// of their own height rather than a padded full one) and `$nv` vectors of `$lanes`
    /// floats.
    macro_rules! simd_kernel {
        ($name:ident, $feature:literal, $nv:literal, $lanes:literal, $vec:ty,
         $zero:path, $load:path, $set1:path, $fma:path, $add:path, $store:path) => {
            /// # Safety
            /// As `kernels::tile`'s, with this kernel's tile and `t.rows == MR`.
            #[target_feature(enable = $feature)]
            pub(super) unsafe fn $name<const MR: usize>(t: &Tile) {
                let (kc, a_lane, a_depth, b_depth) = (t.kc, t.a.lane, t.a.depth, t.b.depth);
                let (c, ldc) = (t.c, t.ldc);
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
                let (mut a, mut b) = (t.a.ptr, t.b.ptr);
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
                debug_assert_eq!(t.rows, MR);
                if t.cols == NR {
                    for (r, row) in acc.iter().enumerate() {
                        for (v, x) in row.iter().enumerate() {
                            // SAFETY: a full tile lies in the caller's block.
                            unsafe {
                                let p = c.add(r * ldc + v * $lanes);
                                let y = if t.load { $add($load(p), *x) } else { *x };
                                $store(p, y);
                            }
                        }
                    }
                } else {
                    let mut tmp = [[0.0f32; NR]; MR];
                    for (dst, row) in tmp.iter_mut().zip(&acc) {
                        for (v, x) in row.iter().enumerate() {
                            // SAFETY: inside `tmp`'s row.
                            unsafe { $store(dst.as_mut_ptr().add(v * $lanes), *x) };
                        }
                    }
                    // SAFETY: as the caller guarantees.
                    unsafe { super::write_back(&tmp, t) };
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
