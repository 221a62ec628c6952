//! A safe, bounds-checked front to the `gemm` crate for row-major `f32` slices.

/// A matrix view: a slice with a row stride and a column stride (in elements).
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    pub data: &'a [f32],
    pub row_stride: usize,
    pub col_stride: usize,
}

impl<'a> View<'a> {
    /// A row-major `rows x cols` matrix.
    pub fn rows(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transpose of a row-major matrix with `cols` columns.
    pub fn transposed(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            row_stride: 1,
            col_stride: cols,
        }
    }

    fn check(&self, rows: usize, cols: usize, what: &str) {
        if rows == 0 || cols == 0 {
            return;
        }
        let last = (rows - 1) * self.row_stride + (cols - 1) * self.col_stride;
        assert!(
            last < self.data.len(),
            "gemm: {what} is {rows}x{cols} with strides ({}, {}) but holds {} elements",
            self.row_stride,
            self.col_stride,
            self.data.len()
        );
    }
}

/// `dst = lhs x rhs` (or `dst += lhs x rhs` with `accumulate`), `dst` row-major `m x n`,
/// `lhs` `m x k`, `rhs` `k x n`, on the calling thread.
///
/// One thread on purpose: on the 2-core machine gbac is tuned on, the same products on
/// rayon's two threads measured 1.6-1.8x *slower* (glimpse CNN forward + backward 67-76 ms
/// against 41-42 ms), so the kernels stay single-threaded.
pub(crate) fn matmul(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    accumulate: bool,
    lhs: View<'_>,
    rhs: View<'_>,
) {
    assert!(
        dst.len() >= m * n,
        "gemm: dst holds {} < {m}x{n}",
        dst.len()
    );
    lhs.check(m, k, "lhs");
    rhs.check(k, n, "rhs");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst[..m * n].fill(0.0);
        }
        return;
    }
    // SAFETY: every index the kernel reads or writes is within the slices (checked above:
    // the largest offset of each operand is below its length), and `dst` does not alias the
    // inputs (it is a unique borrow).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.col_stride as isize,
            lhs.row_stride as isize,
            rhs.data.as_ptr(),
            rhs.col_stride as isize,
            rhs.row_stride as isize,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, n: usize, k: usize, a: &[f32], b: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                out[i * n + j] = (0..k).map(|p| a[i * k + p] * b[p * n + j]).sum();
            }
        }
        out
    }

    #[test]
    fn plain_transposed_and_accumulated_products_match_a_naive_loop() {
        let (m, n, k) = (3, 5, 4);
        let a: Vec<f32> = (0..m * k).map(|i| i as f32 * 0.5 - 2.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| 1.0 - i as f32 * 0.25).collect();
        let want = naive(m, n, k, &a, &b);
        let mut out = vec![7.0; m * n];
        matmul(
            m,
            n,
            k,
            &mut out,
            false,
            View::rows(&a, k),
            View::rows(&b, n),
        );
        assert_eq!(out, want);
        matmul(
            m,
            n,
            k,
            &mut out,
            true,
            View::rows(&a, k),
            View::rows(&b, n),
        );
        assert_eq!(out, want.iter().map(|v| 2.0 * v).collect::<Vec<_>>());
        // a^T stored as k x m, read back transposed.
        let at: Vec<f32> = (0..k * m).map(|i| a[(i % m) * k + i / m]).collect();
        let mut out2 = vec![0.0; m * n];
        matmul(
            m,
            n,
            k,
            &mut out2,
            false,
            View::transposed(&at, m),
            View::rows(&b, n),
        );
        assert_eq!(out2, want);
    }

    #[test]
    #[should_panic(expected = "gemm: rhs is 4x5")]
    fn a_short_operand_is_caught_before_the_kernel() {
        let mut out = vec![0.0; 15];
        matmul(
            3,
            5,
            4,
            &mut out,
            false,
            View::rows(&[0.0; 12], 4),
            View::rows(&[0.0; 19], 5),
        );
    }
}
