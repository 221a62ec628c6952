//! im2col: the patches a valid-padded convolution reads, laid out for one GEMM. Shared by
//! the plain burn path (`cnn`) and the fused convolution (`fused::conv`); a leaf.

use crate::frames::Frames;

/// The patches a valid-padded convolution reads, one row per output position:
/// `[N * OH * OW, C * KH * KW]` (row `(n, oy, ox)`, column `(c, ky, kx)`, the order of a
/// conv weight's `[out, in, kh, kw]` flattened). `u8` pixels are scaled by 1/255.
pub(crate) fn im2col(
    images: Frames<'_>,
    shape: [usize; 4],
    kernel: [usize; 2],
    stride: [usize; 2],
) -> (Vec<f32>, [usize; 2]) {
    let mut out = Vec::new();
    let hw = im2col_into(images, shape, kernel, stride, &mut out);
    (out, hw)
}

/// [`im2col`] into `out` (resized to the patches), so a caller can reuse a buffer.
pub(crate) fn im2col_into(
    images: Frames<'_>,
    shape: [usize; 4],
    kernel: [usize; 2],
    stride: [usize; 2],
    out: &mut Vec<f32>,
) -> [usize; 2] {
    let [n, c, h, w] = shape;
    let (oh, ow) = (
        (h - kernel[0]) / stride[0] + 1,
        (w - kernel[1]) / stride[1] + 1,
    );
    out.clear();
    out.resize(n * oh * ow * c * kernel[0] * kernel[1], 0.0);
    im2col_slice(images, shape, kernel, stride, out);
    [oh, ow]
}

/// [`im2col`] into a slice of exactly `N * OH * OW * C * KH * KW` values.
///
/// # Panics
/// If `out` has another length.
pub(crate) fn im2col_slice(
    images: Frames<'_>,
    shape: [usize; 4],
    kernel: [usize; 2],
    stride: [usize; 2],
    out: &mut [f32],
) {
    match images {
        Frames::U8(v) => fill(
            v,
            |p| f32::from(p) * (1.0 / 255.0),
            shape,
            kernel,
            stride,
            out,
        ),
        Frames::F32(v) => fill(v, |x| x, shape, kernel, stride, out),
    }
}

/// [`im2col`] for one pixel type, so the conversion inlines into the copy loop; the kernel
/// widths gbac's layers use (3, 4, 8) get a copy of fixed length each, which compiles to a few
/// moves instead of a call to `memcpy` per kernel row.
fn fill<T: Copy>(
    src: &[T],
    value: impl Fn(T) -> f32,
    shape: [usize; 4],
    kernel: [usize; 2],
    stride: [usize; 2],
    out: &mut [f32],
) {
    match kernel[1] {
        3 => fill_rows::<T, 3>(src, value, shape, kernel, stride, out),
        4 => fill_rows::<T, 4>(src, value, shape, kernel, stride, out),
        8 => fill_rows::<T, 8>(src, value, shape, kernel, stride, out),
        _ => fill_rows::<T, 0>(src, value, shape, kernel, stride, out),
    }
}

/// [`fill`] with the kernel width `KW` known at compile time (`0`: read from `kernel`).
fn fill_rows<T: Copy, const KW: usize>(
    src: &[T],
    value: impl Fn(T) -> f32,
    [n, c, h, w]: [usize; 4],
    [kh, kw]: [usize; 2],
    [sh, sw]: [usize; 2],
    out: &mut [f32],
) {
    let kw = if KW == 0 { kw } else { KW };
    let (oh, ow) = ((h - kh) / sh + 1, (w - kw) / sw + 1);
    assert_eq!(out.len(), n * oh * ow * c * kh * kw, "im2col: output size");
    let mut at = 0;
    for img in 0..n {
        for oy in 0..oh {
            for ox in 0..ow {
                for ch in 0..c {
                    let plane = (img * c + ch) * h * w;
                    for ky in 0..kh {
                        let base = plane + (oy * sh + ky) * w + ox * sw;
                        out[at..at + kw]
                            .iter_mut()
                            .zip(&src[base..base + kw])
                            .for_each(|(o, &p)| *o = value(p));
                        at += kw;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The patch element `(n, oy, ox; c, ky, kx)` read straight from its definition.
    fn by_definition(
        src: &[f32],
        [n, c, h, w]: [usize; 4],
        [kh, kw]: [usize; 2],
        [sh, sw]: [usize; 2],
    ) -> Vec<f32> {
        let (oh, ow) = ((h - kh) / sh + 1, (w - kw) / sw + 1);
        let mut out = Vec::new();
        for img in 0..n {
            for oy in 0..oh {
                for ox in 0..ow {
                    for ch in 0..c {
                        for ky in 0..kh {
                            for kx in 0..kw {
                                let (y, x) = (oy * sh + ky, ox * sw + kx);
                                out.push(src[((img * c + ch) * h + y) * w + x]);
                            }
                        }
                    }
                }
            }
        }
        out
    }

    #[test]
    fn every_kernel_width_reads_the_patches_of_the_definition() {
        // The fixed widths (3, 4, 8) and the general path (5, 1).
        let shape = [2, 3, 23, 26];
        let src: Vec<f32> = (0..shape.iter().product::<usize>())
            .map(|i| i as f32)
            .collect();
        let pixels: Vec<u8> = (0..src.len()).map(|i| (i * 7 % 256) as u8).collect();
        for (kernel, stride) in [
            ([3, 3], [1, 1]),
            ([4, 4], [2, 2]),
            ([8, 8], [4, 4]),
            ([2, 5], [3, 2]),
            ([3, 1], [1, 1]),
        ] {
            let (cols, _) = im2col(Frames::F32(&src), shape, kernel, stride);
            assert_eq!(
                cols,
                by_definition(&src, shape, kernel, stride),
                "{kernel:?}"
            );
            let scaled: Vec<f32> = pixels
                .iter()
                .map(|&p| f32::from(p) * (1.0 / 255.0))
                .collect();
            let (cols, _) = im2col(Frames::U8(&pixels), shape, kernel, stride);
            assert_eq!(
                cols,
                by_definition(&scaled, shape, kernel, stride),
                "u8 {kernel:?}"
            );
        }
    }
}
