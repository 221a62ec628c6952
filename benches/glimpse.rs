//! Glimpses per second of the retina, against two references measured in the same run:
//! a deliberately straightforward port of the paper's algorithm (copy each patch, then
//! pool it) and the physical limit, a pass that only reads the same bytes and sums them.
//!
//! `cargo bench --bench glimpse` prints criterion's figures for each case and then one
//! table of glimpses/s with the ratios. Pass a filter (`cargo bench --bench glimpse -- 3p`)
//! to run fewer cases.

mod support;

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput};
use gbac::glimpse::{FrameShape, LocationSampler, PatchBox, Retina, RetinaConfig, reference};
use support::{cell, rate, ratio, timed};

/// The cases of the paper: Atari 3p x 40 and 2p x 80, CarRacing 2p x 40.
fn cases() -> [(&'static str, RetinaConfig, FrameShape); 3] {
    [
        (
            "3p x 40 on 210x160",
            RetinaConfig::new(40, 3),
            FrameShape::new(1, 210, 160),
        ),
        (
            "2p x 80 on 210x160",
            RetinaConfig::new(80, 2),
            FrameShape::new(1, 210, 160),
        ),
        (
            "2p x 40 on 96x96",
            RetinaConfig::new(40, 2),
            FrameShape::new(1, 96, 96),
        ),
    ]
}

const BATCHES: [usize; 2] = [8, 256];

/// The implementations compared, in table order.
const FAST: &str = "retina, 1 thread";
const PARALLEL: &str = "retina, rayon";
const PORT: &str = "straightforward port";
const READ: &str = "read-only pass";

/// The timing key of one case, batch and implementation.
fn key(case: usize, batch: usize, implementation: &str) -> String {
    format!("{case}/{batch}/{implementation}")
}

fn frames(shape: FrameShape, batch: usize) -> Vec<u8> {
    let mut state = 0x9e37_79b9u32;
    (0..batch * shape.len())
        .map(|_| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 24) as u8
        })
        .collect()
}

/// Sums every byte of every patch box of every frame: what reading the glimpses' pixels
/// costs, with no pooling and no writes.
fn read_only_pass(frames: &[u8], shape: FrameShape, boxes: &[Vec<PatchBox>]) -> u64 {
    let plane = shape.height * shape.width;
    let mut total = 0u64;
    for (frame, frame_boxes) in frames.chunks_exact(shape.len()).zip(boxes) {
        for channel in frame.chunks_exact(plane) {
            for &[r0, c0, r1, c1] in frame_boxes {
                for row in channel[r0 * shape.width..r1 * shape.width].chunks_exact(shape.width) {
                    total += u64::from(row[c0..c1].iter().map(|&p| u32::from(p)).sum::<u32>());
                }
            }
        }
    }
    total
}

fn bench_glimpse(c: &mut Criterion) {
    for (case, (name, config, shape)) in cases().into_iter().enumerate() {
        let retina = Retina::new(&config, shape).expect("the paper's configurations fit");
        for batch in BATCHES {
            let frames = frames(shape, batch);
            let locations: Vec<[f32; 2]> = LocationSampler::new(batch as u64).take(batch).collect();
            let boxes: Vec<_> = locations.iter().map(|&l| retina.boxes(l)).collect();
            let mut out = vec![0.0f32; retina.output_len(batch)];

            let mut group = c.benchmark_group(format!("glimpse/{name}"));
            group.throughput(Throughput::Elements(batch as u64));
            group.bench_function(BenchmarkId::new(FAST, batch), |b| {
                b.iter_custom(|iters| {
                    timed(&key(case, batch, FAST), iters, || {
                        retina
                            .extract_into(black_box(&frames), &locations, &mut out)
                            .unwrap();
                        black_box(&out);
                    })
                })
            });
            group.bench_function(BenchmarkId::new(PARALLEL, batch), |b| {
                b.iter_custom(|iters| {
                    timed(&key(case, batch, PARALLEL), iters, || {
                        retina
                            .par_extract_into(black_box(&frames), &locations, &mut out)
                            .unwrap();
                        black_box(&out);
                    })
                })
            });
            group.bench_function(BenchmarkId::new(PORT, batch), |b| {
                b.iter_custom(|iters| {
                    timed(&key(case, batch, PORT), iters, || {
                        black_box(reference::extract(
                            &config,
                            shape,
                            black_box(&frames),
                            &locations,
                        ));
                    })
                })
            });
            group.bench_function(BenchmarkId::new(READ, batch), |b| {
                b.iter_custom(|iters| {
                    timed(&key(case, batch, READ), iters, || {
                        black_box(read_only_pass(black_box(&frames), shape, &boxes));
                    })
                })
            });
            group.finish();
        }
    }
}

/// One row per case and batch: glimpses/s of each implementation (median over criterion's
/// samples), then the retina's speed-up over the port and its cost against reading.
fn print_table() {
    let threads = rayon::current_num_threads();
    println!("\nglimpses/s (median of criterion's samples; rayon: {threads} threads)");
    println!(
        "| case | batch | {FAST} | {PARALLEL} | {PORT} | {READ} | retina / port | read / retina | rayon / 1 thread |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (case, (name, _, _)) in cases().into_iter().enumerate() {
        for batch in BATCHES {
            let [fast, parallel, port, read] =
                [FAST, PARALLEL, PORT, READ].map(|i| rate(&key(case, batch, i), batch));
            if [fast, parallel, port, read].iter().all(Option::is_none) {
                continue;
            }
            println!(
                "| {name} | {batch} | {} | {} | {} | {} | {} | {} | {} |",
                cell(fast),
                cell(parallel),
                cell(port),
                cell(read),
                ratio(fast, port),
                ratio(read, fast),
                ratio(parallel, fast),
            );
        }
    }
}

fn main() {
    let mut criterion = support::criterion();
    bench_glimpse(&mut criterion);
    criterion.final_summary();
    print_table();
}
