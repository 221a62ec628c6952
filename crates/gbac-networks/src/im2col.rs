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

/// [`im2col`] for one pixel type, so the conversion inlines into the copy loop.
fn fill<T: Copy>(
    src: &[T],
    value: impl Fn(T) -> f32,
    [n, c, h, w]: [usize; 4],
    [kh, kw]: [usize; 2],
    [sh, sw]: [usize; 2],
    out: &mut [f32],
) {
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
