//! gbac-gemm against the other Rust GEMMs on gbac's own layer shapes, and against the CPU's
//! FMA peak measured in the same run.
//!
//! `cargo bench -p gbac-gemm --bench gemm`: a table of GFLOP/s per shape for gbac-gemm (pool
//! and one thread), the `gemm` crate (one thread, and cut into one row block per core) and
//! matrixmultiply (one thread), each the best of seven interleaved rounds, then the same
//! products through criterion (`-- --bench-criterion`, off by default: the table is the
//! comparison). The FMA peak is independent FMA chains in registers, one thread per core.

use std::time::Instant;

use gbac_gemm::{Isa, MatMut, MatRef, Parallelism, gemm_with, pool};

/// `(name, m, n, k, A transposed, B transposed)`: `C[m, n] = A[m, k] B[k, n]`.
type Shape = (&'static str, usize, usize, usize, bool, bool);

/// The products of one training minibatch of each model, at their real sizes.
const SHAPES: &[Shape] = &[
    ("square 1024", 1024, 1024, 1024, false, false),
    // PPO 84x84, 256 frames: conv forwards (patches x W^T).
    (
        "ppo84 conv1 fwd 102400x32x256",
        102400,
        32,
        256,
        false,
        true,
    ),
    ("ppo84 conv2 fwd 20736x64x512", 20736, 64, 512, false, true),
    ("ppo84 conv3 fwd 12544x64x576", 12544, 64, 576, false, true),
    // Their weight gradients (dz^T x patches) and conv2's input gradient (dz x W).
    ("ppo84 conv2 dW 64x512x20736", 64, 512, 20736, true, false),
    ("ppo84 conv3 dW 64x576x12544", 64, 576, 12544, true, false),
    ("ppo84 conv2 dX 20736x512x64", 20736, 512, 64, false, false),
    ("ppo84 fc fwd 256x512x3136", 256, 512, 3136, false, true),
    // GBAC 3p x 40, 256 samples x 3 patches: the glimpse CNN's first two layers.
    ("gbac conv1 fwd 92928x32x48", 92928, 32, 48, false, true),
    ("gbac conv2 fwd 12288x64x288", 12288, 64, 288, false, true),
    ("gbac conv2 dW 64x288x12288", 64, 288, 12288, true, false),
    // LSTMs: the gates' input projection, the recurrent weights' gradient, a rollout step.
    ("lstm gates 256x1024x768", 256, 1024, 768, false, false),
    (
        "lstm dW_hh 256x1024x256 (sum over 256)",
        256,
        1024,
        256,
        true,
        false,
    ),
    ("lstm step 8x2048x512", 8, 2048, 512, false, false),
];

fn values(len: usize, seed: usize) -> Vec<f32> {
    (0..len)
        .map(|i| (((i * 7 + seed) % 13) as f32 - 6.0) * 0.01)
        .collect()
}

/// GFLOP/s of each candidate: the best of seven rounds, each round timing every candidate
/// once in turn (~0.1 s each), so a drift of the machine's speed hits them alike.
fn rates(flop: f64, candidates: &mut [&mut dyn FnMut()]) -> Vec<f64> {
    let reps: Vec<usize> = candidates
        .iter_mut()
        .map(|f| {
            f();
            let t = Instant::now();
            f();
            ((0.1 / t.elapsed().as_secs_f64().max(1e-7)) as usize).clamp(1, 1000)
        })
        .collect();
    let mut best = vec![f64::MAX; candidates.len()];
    for _ in 0..7 {
        for (i, f) in candidates.iter_mut().enumerate() {
            let t = Instant::now();
            for _ in 0..reps[i] {
                f();
            }
            best[i] = best[i].min(t.elapsed().as_secs_f64() / reps[i] as f64);
        }
    }
    best.into_iter().map(|t| flop / t / 1e9).collect()
}

fn main() {
    let criterion_too = std::env::args().any(|a| a == "--bench-criterion");
    let threads = pool::threads();
    let isa = Isa::detect();
    let peak = gbac_gemm::peak::fma_peak(threads).unwrap_or(f64::NAN);
    let peak1 = gbac_gemm::peak::fma_peak(1).unwrap_or(f64::NAN);
    println!(
        "gbac-gemm kernel {isa:?} {:?}; {threads} threads; FMA peak {peak:.1} GFLOP/s \
         ({peak1:.1} on one core)",
        isa.tile()
    );
    println!(
        "{:42} {:>9} {:>9} {:>9} {:>9} {:>9} {:>7}",
        "GFLOP/s", "gbac", "gbac 1t", "gemm", "gemm 1t", "mmul 1t", "gbac %"
    );
    for &shape in SHAPES {
        let case = Case::new(shape);
        let (m, n) = (case.m, case.n);
        let flop = 2.0 * (m * n * case.k) as f64;
        let c = std::cell::RefCell::new(vec![0.0f32; m * n]);
        let ours = |par| {
            let mut c = c.borrow_mut();
            gemm_with(
                isa,
                MatMut::row_major(&mut c, m, n),
                case.a(),
                case.b(),
                false,
                par,
            );
        };
        // The `gemm` crate on one thread, and on every core: its product cut into row blocks,
        // one per core, on gbac-gemm's pool (the crate's own threads need its `rayon`
        // feature).
        let theirs = |parts: usize| {
            let out = SendPtr(c.borrow_mut().as_mut_ptr());
            let out = &out;
            pool::run(parts, &|part| {
                // SAFETY: the parts write disjoint row blocks of C, which `c` holds.
                unsafe { case.gemm_crate(out.0, m * part / parts..m * (part + 1) / parts) }
            });
        };
        let mmul = || {
            // SAFETY: `c` holds C.
            unsafe { case.matrixmultiply(c.borrow_mut().as_mut_ptr()) }
        };
        let r = rates(
            flop,
            &mut [
                &mut || ours(Parallelism::Pool),
                &mut || ours(Parallelism::Sequential),
                &mut || theirs(threads),
                &mut || theirs(1),
                &mut || mmul(),
            ],
        );
        let (g, g1, t, t1, mm) = (r[0], r[1], r[2], r[3], r[4]);
        println!(
            "{:42} {g:9.1} {g1:9.1} {t:9.1} {t1:9.1} {mm:9.1} {:6.0}%",
            case.name,
            100.0 * g / peak
        );
    }
    if criterion_too {
        let mut crit = criterion::Criterion::default().configure_from_args();
        let mut group = crit.benchmark_group("gemm");
        for &shape in SHAPES {
            let case = Case::new(shape);
            let mut c = vec![0.0f32; case.m * case.n];
            group.throughput(criterion::Throughput::Elements(
                (2 * case.m * case.n * case.k) as u64,
            ));
            group.bench_function(case.name, |bench| {
                bench.iter(|| {
                    let out = MatMut::row_major(&mut c, case.m, case.n);
                    gemm_with(isa, out, case.a(), case.b(), false, Parallelism::Pool)
                })
            });
        }
        group.finish();
    }
}

/// One product's operands, each stored transposed where the shape says so.
struct Case {
    name: &'static str,
    m: usize,
    n: usize,
    k: usize,
    a: Vec<f32>,
    b: Vec<f32>,
    /// A's and B's strides: (row, column).
    a_strides: (usize, usize),
    b_strides: (usize, usize),
}

impl Case {
    fn new((name, m, n, k, ta, tb): Shape) -> Self {
        Self {
            name,
            m,
            n,
            k,
            a: values(m * k, 1),
            b: values(k * n, 2),
            a_strides: if ta { (1, m) } else { (k, 1) },
            b_strides: if tb { (1, k) } else { (n, 1) },
        }
    }

    fn a(&self) -> MatRef<'_> {
        MatRef::new(&self.a, self.m, self.k, self.a_strides.0, self.a_strides.1)
    }

    fn b(&self) -> MatRef<'_> {
        MatRef::new(&self.b, self.k, self.n, self.b_strides.0, self.b_strides.1)
    }

    /// Rows `rows` of `C = A B` by the `gemm` crate on the calling thread.
    ///
    /// # Safety
    /// `c` holds the row-major `m x n` output, whose rows `rows` nobody else touches.
    unsafe fn gemm_crate(&self, c: *mut f32, rows: std::ops::Range<usize>) {
        let ((a_rs, a_cs), (b_rs, b_cs)) = (self.a_strides, self.b_strides);
        // SAFETY: the operands hold their views (checked by `MatRef::new` in `a()`, `b()`).
        unsafe {
            gemm::gemm(
                rows.len(),
                self.n,
                self.k,
                c.add(rows.start * self.n),
                1,
                self.n as isize,
                false,
                self.a.as_ptr().add(rows.start * a_rs),
                a_cs as isize,
                a_rs as isize,
                self.b.as_ptr(),
                b_cs as isize,
                b_rs as isize,
                0.0f32,
                1.0f32,
                false,
                false,
                false,
                gemm::Parallelism::None,
            )
        }
    }

    /// `C = A B` by matrixmultiply.
    ///
    /// # Safety
    /// `c` holds the row-major `m x n` output.
    unsafe fn matrixmultiply(&self, c: *mut f32) {
        let ((a_rs, a_cs), (b_rs, b_cs)) = (self.a_strides, self.b_strides);
        // SAFETY: as in `gemm_crate`.
        unsafe {
            matrixmultiply::sgemm(
                self.m,
                self.k,
                self.n,
                1.0,
                self.a.as_ptr(),
                a_rs as isize,
                a_cs as isize,
                self.b.as_ptr(),
                b_rs as isize,
                b_cs as isize,
                0.0,
                c,
                self.n as isize,
                1,
            )
        }
    }
}

/// C's pointer, shared by the parts that write its disjoint row blocks.
struct SendPtr(*mut f32);
// SAFETY: each part writes its own rows; `pool::run` joins them before C is read.
unsafe impl Sync for SendPtr {}
