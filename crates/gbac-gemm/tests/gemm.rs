//! gbac-gemm against the plain triple loop on every shape class gbac uses, and its kernels,
//! thread counts and splits against each other, bit for bit.

use gbac_gemm::{Isa, KC, MatMut, MatRef, Parallelism, gemm, gemm_with, pool, reference};
use proptest::prelude::*;

/// Deterministic values in [-1, 1) with a few exact zeros and larger magnitudes mixed in.
fn values(len: usize, seed: u64) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..len)
        .map(|i| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = ((s >> 40) as f32) / (1u64 << 24) as f32 * 2.0 - 1.0;
            match i % 17 {
                0 => 0.0,
                5 => u * 8.0,
                _ => u,
            }
        })
        .collect()
}

/// An operand: its storage and whether the view is of its transpose.
struct Operand {
    data: Vec<f32>,
    rows: usize,
    cols: usize,
    transposed: bool,
}

impl Operand {
    fn new(rows: usize, cols: usize, transposed: bool, seed: u64) -> Self {
        Self {
            data: values(rows * cols, seed),
            rows,
            cols,
            transposed,
        }
    }
    fn view(&self) -> MatRef<'_> {
        if self.transposed {
            MatRef::row_major(&self.data, self.cols, self.rows).t()
        } else {
            MatRef::row_major(&self.data, self.rows, self.cols)
        }
    }
}

/// One product's check: every kernel, sequential, pooled and split 1-5 ways, all the same
/// bits, and within rounding of the reference.
fn check(m: usize, n: usize, k: usize, ta: bool, tb: bool, accumulate: bool, ldc_pad: usize) {
    let a = Operand::new(m, k, ta, (m * 31 + k) as u64);
    let b = Operand::new(k, n, tb, (k * 17 + n) as u64);
    let ldc = n + ldc_pad;
    let c0 = values(m.max(1) * ldc, 99);
    let mut want = c0.clone();
    reference(
        MatMut::new(&mut want, m, n, ldc),
        a.view(),
        b.view(),
        accumulate,
    );
    let mut first: Option<Vec<f32>> = None;
    for isa in Isa::all_available() {
        let mut runs: Vec<(String, Vec<f32>)> = Vec::new();
        for par in [Parallelism::Sequential, Parallelism::Pool] {
            let mut c = c0.clone();
            gemm_with(
                isa,
                MatMut::new(&mut c, m, n, ldc),
                a.view(),
                b.view(),
                accumulate,
                par,
            );
            runs.push((format!("{isa:?} {par:?}"), c));
        }
        for parts in 1..=5 {
            let mut c = c0.clone();
            gemm_with(
                isa,
                MatMut::new(&mut c, m, n, ldc),
                a.view(),
                b.view(),
                accumulate,
                Parallelism::Parts(parts),
            );
            runs.push((format!("{isa:?} in {parts} parts"), c));
        }
        for (name, c) in runs {
            let first = first.get_or_insert_with(|| c.clone());
            assert!(
                c.iter()
                    .zip(first.iter())
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "{m}x{n}x{k} (ta {ta}, tb {tb}, acc {accumulate}): {name} differs in its bits"
            );
        }
    }
    let got = first.expect("the portable kernel is always available");
    for i in 0..m {
        for j in 0..n {
            let idx = i * ldc + j;
            // The error bound of a length-k dot product in f32, on |a| |b|.
            let scale: f32 = (0..k)
                .map(|p| (a.view().get(i, p) * b.view().get(p, j)).abs())
                .sum::<f32>()
                + if accumulate { c0[idx].abs() } else { 0.0 };
            let tol = 2.0 * (k as f32 + 2.0) * f32::EPSILON * scale + 1e-30;
            assert!(
                (got[idx] - want[idx]).abs() <= tol,
                "{m}x{n}x{k} (ta {ta}, tb {tb}, acc {accumulate}): C[{i}, {j}] = {} against \
                 the triple loop's {} (tolerance {tol})",
                got[idx],
                want[idx]
            );
        }
    }
    // Padding between rows is never written.
    for i in 0..m {
        for j in n..ldc {
            assert_eq!(got[i * ldc + j].to_bits(), c0[i * ldc + j].to_bits());
        }
    }
}

#[test]
fn tiny_and_edge_shapes_match_the_triple_loop() {
    for (m, n, k) in [
        (1, 1, 1),
        (1, 7, 3),
        (5, 1, 9),
        (6, 16, 1),
        (7, 17, 5),
        (11, 31, 13),
        (12, 32, 8),
        (13, 33, 2),
        (25, 49, 19),
    ] {
        for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
            check(m, n, k, ta, tb, false, 0);
            check(m, n, k, ta, tb, true, 3);
        }
    }
}

#[test]
fn products_deeper_than_one_slab_match_the_triple_loop() {
    for k in [KC - 1, KC, KC + 1, 2 * KC + 37] {
        check(9, 20, k, false, false, false, 0);
        check(9, 20, k, true, false, true, 0);
        check(9, 20, k, false, true, false, 1);
    }
}

#[test]
fn blocks_wider_and_taller_than_the_packing_blocks_match() {
    // m past MC (144), n past NC (3072).
    check(301, 40, 70, false, false, false, 0);
    check(3, 3100, 11, false, false, true, 0);
    check(150, 3090, 6, true, true, false, 2);
}

/// gbac's layer shapes, shrunk in their large dimension where it only repeats blocks.
#[test]
fn the_layer_shapes_match_the_triple_loop() {
    // Convolution forward: patches [rows, C*KH*KW] x W^T; the first glimpse layer, PPO's
    // conv2, PPO+LSTM's 15 x 15 layer.
    check(400, 32, 48, false, true, false, 0);
    check(324, 64, 512, false, true, false, 0);
    check(130, 32, 225, false, true, false, 0);
    // Weight gradients: dz^T [O, rows] x patches [rows, K].
    check(32, 48, 900, true, false, false, 0);
    check(64, 576, 300, true, false, false, 0);
    // Input gradients: dz [rows, O] x W [O, K].
    check(200, 512, 64, false, false, false, 0);
    // LSTM: one rollout step's recurrent product (accumulated onto the projected gates),
    // the gates' input projection, the recurrent weights' gradient.
    check(8, 2048, 512, false, false, true, 0);
    check(256, 1024, 96, false, false, false, 0);
    check(384, 1536, 64, true, false, true, 0);
    // A fully connected layer on a minibatch.
    check(64, 512, 700, false, true, false, 0);
}

#[test]
fn zero_sized_products_leave_or_zero_the_output() {
    let mut c = vec![3.0f32; 6];
    gemm(
        MatMut::row_major(&mut c, 2, 3),
        MatRef::row_major(&[], 2, 0),
        MatRef::row_major(&[], 0, 3),
        true,
        Parallelism::Pool,
    );
    assert_eq!(c, vec![3.0; 6]);
    gemm(
        MatMut::row_major(&mut c, 2, 3),
        MatRef::row_major(&[], 2, 0),
        MatRef::row_major(&[], 0, 3),
        false,
        Parallelism::Pool,
    );
    assert_eq!(c, vec![0.0; 6]);
    let mut none: Vec<f32> = Vec::new();
    gemm(
        MatMut::row_major(&mut none, 0, 3),
        MatRef::row_major(&[], 0, 4),
        MatRef::row_major(&[0.0; 12], 4, 3),
        false,
        Parallelism::Pool,
    );
}

#[test]
#[should_panic(expected = "C (2x3) = A (2x4) x B (5x3) does not agree")]
fn mismatched_shapes_name_every_operand() {
    let mut c = vec![0.0f32; 6];
    gemm(
        MatMut::row_major(&mut c, 2, 3),
        MatRef::row_major(&[0.0; 8], 2, 4),
        MatRef::row_major(&[0.0; 15], 5, 3),
        false,
        Parallelism::Sequential,
    );
}

#[test]
#[should_panic(expected = "reaches element 11, but its slice holds 10")]
fn a_view_past_its_slice_is_caught() {
    MatRef::row_major(&[0.0; 10], 3, 4);
}

#[test]
#[should_panic(expected = "needs 12 elements, but its slice holds 11")]
fn an_output_past_its_slice_is_caught() {
    let mut c = vec![0.0f32; 11];
    MatMut::row_major(&mut c, 3, 4);
}

#[test]
fn a_panic_in_a_pool_part_reaches_the_caller_and_the_pool_survives() {
    let caught = std::panic::catch_unwind(|| {
        pool::run(2, &|part| {
            if part == 1 {
                panic!("part one fails");
            }
        })
    });
    assert!(caught.is_err());
    // The pool still runs jobs.
    let hits = std::sync::atomic::AtomicUsize::new(0);
    pool::run(3, &|_| {
        hits.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    });
    assert_eq!(hits.into_inner(), 3);
}

#[test]
fn products_from_several_threads_at_once_are_right() {
    // Two threads share the pool: one gets it, the other runs on its own thread.
    std::thread::scope(|s| {
        for t in 0..3 {
            s.spawn(move || {
                for _ in 0..5 {
                    let (m, n, k) = (160 + t, 70, 400);
                    let a = values(m * k, t as u64);
                    let b = values(k * n, 7);
                    let (mut c, mut want) = (vec![0.0; m * n], vec![0.0; m * n]);
                    let (av, bv) = (MatRef::row_major(&a, m, k), MatRef::row_major(&b, k, n));
                    gemm(
                        MatMut::row_major(&mut c, m, n),
                        av,
                        bv,
                        false,
                        Parallelism::Pool,
                    );
                    gemm(
                        MatMut::row_major(&mut want, m, n),
                        av,
                        bv,
                        false,
                        Parallelism::Sequential,
                    );
                    assert_eq!(c, want);
                }
            });
        }
    });
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn random_shapes_and_layouts_match(
        m in 1usize..40,
        n in 1usize..70,
        k in 1usize..300,
        ta in any::<bool>(),
        tb in any::<bool>(),
        accumulate in any::<bool>(),
        pad in 0usize..3,
    ) {
        check(m, n, k, ta, tb, accumulate, pad);
    }
}
