//! Pixel types the retina reads, and the pooling kernel behind them.

use std::ops::AddAssign;

mod sealed {
    pub trait Sealed {}
    impl Sealed for u8 {}
    impl Sealed for f32 {}
}

/// A pixel type the retina can read: `u8` (raw frames, glimpse values are means / 255) or
/// `f32` (already normalised frames such as CarRacing's, glimpse values are plain means).
///
/// Sealed: the two implementations are the only ones.
///
/// ```
/// use gbac_glimpse::Pixel;
///
/// assert_eq!(<u8 as Pixel>::FULL_SCALE, 255.0);
/// assert_eq!(<f32 as Pixel>::FULL_SCALE, 1.0);
/// ```
pub trait Pixel: Copy + Send + Sync + sealed::Sealed + 'static {
    /// The value that maps to 1.0 in a glimpse: 255 for `u8`, 1 for `f32`.
    const FULL_SCALE: f32;

    /// The pixel as an `f32`, unscaled.
    fn to_f32(self) -> f32;

    /// Writes the `factor`-pooled `out.len() = g * g` means of the square of side
    /// `g * factor` at `(row0, col0)` of `plane` (one channel, rows of `width` values).
    #[doc(hidden)]
    fn pool_square(
        plane: &[Self],
        width: usize,
        origin: [usize; 2],
        factor: usize,
        out: &mut [f32],
    );
}

impl Pixel for u8 {
    const FULL_SCALE: f32 = 255.0;

    #[inline]
    fn to_f32(self) -> f32 {
        f32::from(self)
    }

    #[inline]
    fn pool_square(plane: &[u8], width: usize, origin: [usize; 2], factor: usize, out: &mut [f32]) {
        let inv = 1.0 / ((factor * factor) as f32 * 255.0);
        // The narrowest accumulator that cannot overflow: a sum of factor^2 values of 255.
        if factor <= 16 {
            pool_square_with::<u8, u16>(plane, width, origin, factor, inv, out);
        } else if factor <= 4096 {
            pool_square_with::<u8, u32>(plane, width, origin, factor, inv, out);
        } else {
            pool_square_with::<u8, f64>(plane, width, origin, factor, inv, out);
        }
    }
}

impl Pixel for f32 {
    const FULL_SCALE: f32 = 1.0;

    #[inline]
    fn to_f32(self) -> f32 {
        self
    }

    #[inline]
    fn pool_square(
        plane: &[f32],
        width: usize,
        origin: [usize; 2],
        factor: usize,
        out: &mut [f32],
    ) {
        let inv = 1.0 / (factor * factor) as f32;
        pool_square_with::<f32, f32>(plane, width, origin, factor, inv, out);
    }
}

/// An accumulator for sums of pixels.
trait Accumulator: Copy + Default + AddAssign {
    fn to_f32(self) -> f32;
}

impl Accumulator for u16 {
    #[inline]
    fn to_f32(self) -> f32 {
        f32::from(self)
    }
}

impl Accumulator for u32 {
    #[inline]
    fn to_f32(self) -> f32 {
        self as f32
    }
}

impl Accumulator for f32 {
    #[inline]
    fn to_f32(self) -> f32 {
        self
    }
}

impl Accumulator for f64 {
    #[inline]
    fn to_f32(self) -> f32 {
        self as f32
    }
}

/// Columns of accumulated sums kept on the stack; wider patches are pooled in strips.
const STRIP: usize = 512;

/// Average-pools a `g*factor` square into `g x g` values, each `sum * inv`.
///
/// Rows are first summed vertically into a strip of accumulators (a widening add over
/// contiguous memory, which vectorises), then each run of `factor` sums is reduced
/// horizontally. Nothing is allocated.
#[inline]
fn pool_square_with<P, A>(
    plane: &[P],
    width: usize,
    [row0, col0]: [usize; 2],
    factor: usize,
    inv: f32,
    out: &mut [f32],
) where
    P: Copy,
    A: Accumulator + From<P>,
{
    let g = out.len().isqrt();
    debug_assert_eq!(g * g, out.len());
    if factor == 1 {
        for (r, out_row) in out.chunks_exact_mut(g).enumerate() {
            let start = (row0 + r) * width + col0;
            for (o, &p) in out_row.iter_mut().zip(&plane[start..start + g]) {
                *o = A::from(p).to_f32() * inv;
            }
        }
        return;
    }
    if factor > STRIP {
        // Degenerate retinas (a pooling factor above the strip): sum each block directly.
        for (r, out_row) in out.chunks_exact_mut(g).enumerate() {
            for (j, o) in out_row.iter_mut().enumerate() {
                let mut sum = A::default();
                for k in 0..factor {
                    let start = (row0 + r * factor + k) * width + col0 + j * factor;
                    for &p in &plane[start..start + factor] {
                        sum += A::from(p);
                    }
                }
                *o = sum.to_f32() * inv;
            }
        }
        return;
    }
    let groups_per_strip = STRIP / factor;
    let mut acc = [A::default(); STRIP];
    for (r, out_row) in out.chunks_exact_mut(g).enumerate() {
        let first_row = row0 + r * factor;
        for (strip, out_strip) in out_row.chunks_mut(groups_per_strip).enumerate() {
            let strip_width = out_strip.len() * factor;
            let col = col0 + strip * groups_per_strip * factor;
            let acc = &mut acc[..strip_width];
            let start = first_row * width + col;
            for (a, &p) in acc.iter_mut().zip(&plane[start..start + strip_width]) {
                *a = A::from(p);
            }
            for k in 1..factor {
                let start = (first_row + k) * width + col;
                for (a, &p) in acc.iter_mut().zip(&plane[start..start + strip_width]) {
                    *a += A::from(p);
                }
            }
            match factor {
                2 => reduce_runs::<A, 2>(acc, inv, out_strip),
                4 => reduce_runs::<A, 4>(acc, inv, out_strip),
                8 => reduce_runs::<A, 8>(acc, inv, out_strip),
                _ => {
                    for (o, run) in out_strip.iter_mut().zip(acc.chunks_exact(factor)) {
                        let mut sum = A::default();
                        for &a in run {
                            sum += a;
                        }
                        *o = sum.to_f32() * inv;
                    }
                }
            }
        }
    }
}

/// Sums each run of `F` accumulators into one output value; `F` known at compile time.
#[inline(always)]
fn reduce_runs<A: Accumulator, const F: usize>(acc: &[A], inv: f32, out: &mut [f32]) {
    for (o, run) in out.iter_mut().zip(acc.chunks_exact(F)) {
        let mut sum = run[0];
        for &a in &run[1..] {
            sum += a;
        }
        *o = sum.to_f32() * inv;
    }
}
