//! Single-precision matrix products, `C = A B` or `C += A B`, for gbac's layer shapes.
//!
//! The loops are BLIS's: `B` is packed into panels of `NR` columns per `KC`-deep slab, `A`
//! into panels of `MR` rows per `MC x KC` block, and a register-blocked micro-kernel
//! (`6 x 16` on AVX2 + FMA, `12 x 32` on AVX-512, a portable `mul_add` one elsewhere)
//! computes each `MR x NR` tile of `C`. The instruction set is detected at run time, so one
//! binary runs on every x86-64 CPU and takes the widest kernel it has.
//!
//! **The same bits everywhere.** Every element of `C` is summed in the same order by every
//! kernel and every split of the work: a fused multiply-add per `k` in increasing order
//! within each `KC`-deep slab, starting from zero, then the slab's sum added to `C` (or
//! written, for the first slab of an overwriting product). So the product does not depend
//! on the number of threads, on how the work is split, nor on whether the CPU has AVX-512:
//! the tests check the three kernels and every thread count against each other bit for bit,
//! and all of them against a plain triple loop ([`reference()`]).
//!
//! **Both cores.** [`Parallelism::Pool`] splits a product into one part per core (along the
//! rows of `C` when it has many, else along its columns) and runs the parts on a persistent
//! pool ([`pool`]): the calling thread takes the first part, parked workers the others, so
//! no thread is spawned per call. Products too small to pay for the hand-off run on the
//! calling thread.
//!
//! ```
//! use gbac_gemm::{gemm, MatMut, MatRef, Parallelism};
//!
//! // [2 x 3] x [3 x 2], row-major.
//! let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
//! let b = [7.0, 8.0, 9.0, 10.0, 11.0, 12.0];
//! let mut c = [0.0f32; 4];
//! gemm(
//!     MatMut::row_major(&mut c, 2, 2),
//!     MatRef::row_major(&a, 2, 3),
//!     MatRef::row_major(&b, 3, 2),
//!     false,
//!     Parallelism::Pool,
//! );
//! assert_eq!(c, [58.0, 64.0, 139.0, 154.0]);
//!
//! // A transposed operand is a view, not a copy: C += A^T A.
//! let mut g = [0.0f32; 9];
//! gemm(
//!     MatMut::row_major(&mut g, 3, 3),
//!     MatRef::row_major(&a, 2, 3).t(),
//!     MatRef::row_major(&a, 2, 3),
//!     true,
//!     Parallelism::Sequential,
//! );
//! assert_eq!(g[0], 1.0 * 1.0 + 4.0 * 4.0);
//! ```

#![warn(missing_docs)]

mod kernels;
mod pack;
pub mod peak;
pub mod pool;

use std::cell::RefCell;

pub use kernels::Isa;
use kernels::{Panel, Tile};

/// Depth of one packed slab: the `k` of each micro-kernel call. Fixed for every kernel, so
/// every kernel sums in the same order (see the crate's docs).
pub const KC: usize = 256;
/// Rows of `A` packed per block (a multiple of every kernel's `MR`): `MC x KC` floats stay
/// in the core's L2 cache.
const MC: usize = 144;
/// Columns of `B` packed per block (a multiple of every kernel's `NR`).
const NC: usize = 3072;

/// A read-only matrix view: `rows x cols` elements of `data` at `row_stride` and
/// `col_stride` (in elements). Row-major, column-major and transposed views of either are
/// all views, never copies.
#[derive(Clone, Copy, Debug)]
pub struct MatRef<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl<'a> MatRef<'a> {
    /// A view with explicit strides.
    ///
    /// # Panics
    /// When the view reaches past the end of `data`.
    ///
    /// ```
    /// // Every other column of a 2 x 4 row-major matrix.
    /// let m = gbac_gemm::MatRef::new(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0], 2, 2, 4, 2);
    /// assert_eq!(m.get(1, 1), 7.0);
    /// ```
    pub fn new(
        data: &'a [f32],
        rows: usize,
        cols: usize,
        row_stride: usize,
        col_stride: usize,
    ) -> Self {
        let view = Self {
            data,
            rows,
            cols,
            row_stride,
            col_stride,
        };
        view.check();
        view
    }

    /// A contiguous row-major `rows x cols` matrix.
    ///
    /// ```
    /// let m = gbac_gemm::MatRef::row_major(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2, 3);
    /// assert_eq!(m.get(1, 0), 4.0);
    /// ```
    pub fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, cols, 1)
    }

    /// A contiguous column-major `rows x cols` matrix.
    ///
    /// ```
    /// let m = gbac_gemm::MatRef::col_major(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2, 3);
    /// assert_eq!(m.get(1, 0), 2.0);
    /// ```
    pub fn col_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, 1, rows)
    }

    /// The transpose (a view).
    ///
    /// ```
    /// let m = gbac_gemm::MatRef::row_major(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 2, 3).t();
    /// assert_eq!((m.rows(), m.cols(), m.get(2, 1)), (3, 2, 6.0));
    /// ```
    pub fn t(self) -> Self {
        Self {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
        }
    }

    /// Rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The element at `(row, col)`.
    ///
    /// # Panics
    /// When `(row, col)` is outside the matrix.
    pub fn get(&self, row: usize, col: usize) -> f32 {
        assert!(
            row < self.rows && col < self.cols,
            "gbac-gemm: ({row}, {col}) is outside a {}x{} matrix",
            self.rows,
            self.cols
        );
        self.data[row * self.row_stride + col * self.col_stride]
    }

    fn check(&self) {
        if self.rows == 0 || self.cols == 0 {
            return;
        }
        let last = (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride;
        assert!(
            last < self.data.len(),
            "gbac-gemm: a {}x{} view with strides ({}, {}) reaches element {last}, but its \
             slice holds {}",
            self.rows,
            self.cols,
            self.row_stride,
            self.col_stride,
            self.data.len()
        );
    }
}

/// The output: a row-major `rows x cols` matrix in `data`, rows `row_stride` apart.
#[derive(Debug)]
pub struct MatMut<'a> {
    data: &'a mut [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
}

impl<'a> MatMut<'a> {
    /// Rows `row_stride >= cols` elements apart (a block of a wider matrix).
    ///
    /// # Panics
    /// When `row_stride < cols` or the matrix reaches past the end of `data`.
    ///
    /// ```
    /// let mut wide = [0.0f32; 8];
    /// let c = gbac_gemm::MatMut::new(&mut wide, 2, 3, 4);
    /// assert_eq!((c.rows(), c.cols()), (2, 3));
    /// ```
    pub fn new(data: &'a mut [f32], rows: usize, cols: usize, row_stride: usize) -> Self {
        assert!(
            row_stride >= cols || rows <= 1,
            "gbac-gemm: an output of {cols} columns needs a row stride of at least {cols}, \
             got {row_stride}"
        );
        if rows > 0 && cols > 0 {
            let need = (rows - 1) * row_stride + cols;
            assert!(
                need <= data.len(),
                "gbac-gemm: a {rows}x{cols} output with row stride {row_stride} needs {need} \
                 elements, but its slice holds {}",
                data.len()
            );
        }
        Self {
            data,
            rows,
            cols,
            row_stride,
        }
    }

    /// A contiguous row-major `rows x cols` matrix.
    ///
    /// ```
    /// let mut c = [0.0f32; 6];
    /// assert_eq!(gbac_gemm::MatMut::row_major(&mut c, 2, 3).cols(), 3);
    /// ```
    pub fn row_major(data: &'a mut [f32], rows: usize, cols: usize) -> Self {
        Self::new(data, rows, cols, cols)
    }

    /// Rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns.
    pub fn cols(&self) -> usize {
        self.cols
    }
}

/// Where a product runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Parallelism {
    /// On the calling thread alone.
    Sequential,
    /// In exactly this many parts on the pool, whatever the product's size (at most one per
    /// row or column of tiles): the result is the same bits for every count, which is what
    /// the tests check with it.
    Parts(usize),
    /// On every core, through the persistent [`pool`], when the product is large enough to
    /// pay for the hand-off (at least [`PARALLEL_MACS`] multiply-adds); on the calling thread
    /// otherwise, and when the pool is already busy (a product started from inside another
    /// pool job, or while another thread holds the pool).
    #[default]
    Pool,
}

/// Products of fewer multiply-adds than this run on the calling thread even with
/// [`Parallelism::Pool`]: about 50 us of one core's work, where waking a parked worker and
/// waiting for it costs several microseconds.
pub const PARALLEL_MACS: usize = 1 << 22;

/// `C = A B`, or `C += A B` with `accumulate`, on the CPU's widest kernel ([`Isa::detect`]).
///
/// `A` is `m x k`, `B` `k x n`, `C` `m x n`. With `k = 0`, `C` is zeroed (or left as it is
/// when accumulating).
///
/// # Panics
/// When the shapes do not agree (the message names them).
pub fn gemm(c: MatMut<'_>, a: MatRef<'_>, b: MatRef<'_>, accumulate: bool, par: Parallelism) {
    gemm_with(Isa::detect(), c, a, b, accumulate, par);
}

/// [`gemm`] on a chosen kernel (to compare kernels; the result is the same bits on every
/// one).
///
/// # Panics
/// When the shapes do not agree, or the CPU lacks `isa` ([`Isa::available`]).
///
/// ```
/// use gbac_gemm::{gemm_with, Isa, MatMut, MatRef, Parallelism};
/// let a = [1.5f32, -2.0, 0.25, 4.0];
/// let (mut c1, mut c2) = ([0.0f32; 4], [0.0f32; 4]);
/// for (isa, c) in [(Isa::Portable, &mut c1), (Isa::detect(), &mut c2)] {
///     let (x, y) = (MatRef::row_major(&a, 2, 2), MatRef::row_major(&a, 2, 2));
///     gemm_with(isa, MatMut::row_major(c, 2, 2), x, y, false, Parallelism::Sequential);
/// }
/// assert_eq!(c1, c2);
/// ```
pub fn gemm_with(
    isa: Isa,
    c: MatMut<'_>,
    a: MatRef<'_>,
    b: MatRef<'_>,
    accumulate: bool,
    par: Parallelism,
) {
    assert!(
        isa.available(),
        "gbac-gemm: this CPU has no {isa:?} (detected: {:?})",
        Isa::detect()
    );
    let (m, n, k) = dims(&c, &a, &b);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                c.data[r * c.row_stride..r * c.row_stride + n].fill(0.0);
            }
        }
        return;
    }
    let parts = match par {
        Parallelism::Sequential => 1,
        Parallelism::Pool if m * n * k >= PARALLEL_MACS => pool::threads(),
        Parallelism::Pool => 1,
        Parallelism::Parts(parts) => parts.max(1),
    };
    in_parts(isa, parts, c, a, b, accumulate);
}

/// `C (m x n) = A (m x k) B (k x n)`'s sizes, after checking that the shapes agree.
fn dims(c: &MatMut<'_>, a: &MatRef<'_>, b: &MatRef<'_>) -> (usize, usize, usize) {
    let (m, n, k) = (c.rows, c.cols, a.cols);
    assert!(
        a.rows == m && b.rows == k && b.cols == n,
        "gbac-gemm: C ({m}x{n}) = A ({}x{}) x B ({}x{}) does not agree",
        a.rows,
        a.cols,
        b.rows,
        b.cols
    );
    (m, n, k)
}

fn in_parts(isa: Isa, parts: usize, c: MatMut<'_>, a: MatRef<'_>, b: MatRef<'_>, accumulate: bool) {
    let (m, n) = (c.rows, c.cols);
    let out = Out {
        ptr: c.data.as_mut_ptr(),
        row_stride: c.row_stride,
    };
    let (mr, nr) = isa.tile();
    // Split along the dimension with more tiles; each part packs its own share of `A` and
    // `B` (the other operand in full), so the parts share nothing but `C`'s disjoint blocks.
    let split_rows = m.div_ceil(mr) >= n.div_ceil(nr);
    let (len, unit) = if split_rows { (m, mr) } else { (n, nr) };
    let parts = parts.min(len.div_ceil(unit)).max(1);
    let range = |p: usize| {
        let units = len.div_ceil(unit);
        let (lo, hi) = (units * p / parts, units * (p + 1) / parts);
        (lo * unit).min(len)..(hi * unit).min(len)
    };
    let run = |p: usize| {
        let r = range(p);
        let (rows, cols) = if split_rows { (r, 0..n) } else { (0..m, r) };
        // SAFETY: parts write disjoint blocks of C (their rows or their columns), inside the
        // output checked by `MatMut::new`; the borrow of `c` outlives `pool::run`.
        unsafe { block(isa, out, a, b, rows, cols, accumulate) };
    };
    if parts > 1 {
        pool::run(parts, &run);
    } else {
        run(0);
    }
}

/// The plain triple loop, in `f32`, `k` in increasing order: the reference every kernel is
/// tested against (to rounding: the kernels sum by slabs of [`KC`] with fused multiply-adds).
///
/// ```
/// use gbac_gemm::{reference, MatMut, MatRef};
/// let mut c = [1.0f32; 1];
/// reference(MatMut::row_major(&mut c, 1, 1), MatRef::row_major(&[2.0, 3.0], 1, 2),
///           MatRef::row_major(&[4.0, 5.0], 2, 1), true);
/// assert_eq!(c, [24.0]);
/// ```
pub fn reference(c: MatMut<'_>, a: MatRef<'_>, b: MatRef<'_>, accumulate: bool) {
    let (m, n, k) = dims(&c, &a, &b);
    for i in 0..m {
        for j in 0..n {
            let mut s = 0.0f32;
            for p in 0..k {
                s += a.get(i, p) * b.get(p, j);
            }
            let dst = &mut c.data[i * c.row_stride + j];
            *dst = if accumulate { *dst + s } else { s };
        }
    }
}

/// `C`'s pointer, shared by the parts (each writes its own block).
#[derive(Clone, Copy)]
struct Out {
    ptr: *mut f32,
    row_stride: usize,
}
// SAFETY: the parts of one product write disjoint blocks of C and are joined before the
// product returns.
unsafe impl Send for Out {}
unsafe impl Sync for Out {}

/// A panel of `A` or `B` is read where it lies, without packing, when the other operand is
/// at most this wide (rows of `C` for `B`, columns for `A`): packing costs a copy of the
/// operand for every multiply-add it saves, so it pays only when the panel is reused often.
/// gbac's weight gradients (`dz^T x patches`: 32-64 rows, tens of thousands deep) and a
/// rollout step's LSTM product (8 rows) read both or one operand in place.
const DIRECT_MAX: usize = 64;

#[derive(Default)]
struct Buffers {
    a: pack::Buffer,
    b: pack::Buffer,
    edge_b: pack::Buffer,
}

thread_local! {
    /// Each thread's packing buffers, reused across calls.
    static BUFFERS: RefCell<Buffers> = RefCell::new(Buffers::default());
}

/// The block `rows x cols` of `C = A B` (or `+=`), BLIS's five loops.
///
/// # Safety
/// `out` must point to a row-major output that holds every element of the block, which no
/// other thread touches during the call.
unsafe fn block(
    isa: Isa,
    out: Out,
    a: MatRef<'_>,
    b: MatRef<'_>,
    rows: std::ops::Range<usize>,
    cols: std::ops::Range<usize>,
    accumulate: bool,
) {
    let k = a.cols;
    let (mr, nr) = isa.tile();
    // Read in place (see DIRECT_MAX): A with either stride 1, B with contiguous rows.
    let direct_a = cols.len() <= DIRECT_MAX && (a.col_stride == 1 || a.row_stride == 1);
    let direct_b = rows.len() <= DIRECT_MAX && b.col_stride == 1;
    BUFFERS.with(|buffers| {
        let mut buffers = buffers.borrow_mut();
        let bufs = &mut *buffers;
        let mut jc = cols.start;
        while jc < cols.end {
            let nc = NC.min(cols.end - jc);
            let mut pc = 0;
            while pc < k {
                let kc = KC.min(k - pc);
                let packed_b: &[f32] = if direct_b {
                    &[]
                } else {
                    bufs.b.pack_b(b, pc, kc, jc, nc, nr)
                };
                let load = accumulate || pc > 0;
                let mut ic = rows.start;
                while ic < rows.end {
                    let mc = MC.min(rows.end - ic);
                    let packed_a: &[f32] = if direct_a {
                        &[]
                    } else {
                        bufs.a.pack_a(a, ic, mc, pc, kc, mr)
                    };
                    for (jp, jr) in (0..nc).step_by(nr).enumerate() {
                        let ncols = nr.min(nc - jr);
                        let b_panel = if !direct_b {
                            Panel {
                                ptr: packed_b[jp * kc * nr..].as_ptr(),
                                lane: 1,
                                depth: nr as isize,
                            }
                        } else if ncols == nr {
                            Panel {
                                ptr: b.data[pc * b.row_stride + jc + jr..].as_ptr(),
                                lane: 1,
                                depth: b.row_stride as isize,
                            }
                        } else {
                            let edge = bufs.edge_b.pack_b(b, pc, kc, jc + jr, ncols, nr);
                            Panel {
                                ptr: edge.as_ptr(),
                                lane: 1,
                                depth: nr as isize,
                            }
                        };
                        for (ip, ir) in (0..mc).step_by(mr).enumerate() {
                            let nrows = mr.min(mc - ir);
                            let a_panel = if !direct_a {
                                Panel {
                                    ptr: packed_a[ip * kc * mr..].as_ptr(),
                                    lane: 1,
                                    depth: mr as isize,
                                }
                            } else {
                                // In place, edge tiles too: the kernel of `nrows` rows reads
                                // only those.
                                let start = (ic + ir) * a.row_stride + pc * a.col_stride;
                                Panel {
                                    ptr: a.data[start..].as_ptr(),
                                    lane: a.row_stride as isize,
                                    depth: a.col_stride as isize,
                                }
                            };
                            let tile = Tile {
                                kc,
                                a: a_panel,
                                b: b_panel,
                                // SAFETY: the tile's first element, inside the block.
                                c: unsafe { out.ptr.add((ic + ir) * out.row_stride + jc + jr) },
                                ldc: out.row_stride,
                                rows: nrows,
                                cols: ncols,
                                load,
                            };
                            // SAFETY: each panel holds kc depths of the tile's rows and of a
                            // full tile's columns (packed and zero-padded, or the operand's
                            // view, in bounds by MatRef's check); the tile (ic + ir.., jc +
                            // jr..) of nrows x ncols lies in the block, which the caller
                            // guarantees is ours.
                            unsafe { kernels::tile(isa, &tile) };
                        }
                    }
                    ic += mc;
                }
                pc += kc;
            }
            jc += nc;
        }
    });
}
