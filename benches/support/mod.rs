#![allow(dead_code)] // each bench uses a different part
//! What the benches share: criterion timings kept for a summary table printed at the end,
//! so that ratios between implementations come out of one run.

use std::collections::BTreeMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Per-iteration seconds of every timed call, by key (global: a routine may run on a
/// thread pool's thread).
static TIMINGS: Mutex<BTreeMap<String, Vec<f64>>> = Mutex::new(BTreeMap::new());

/// Runs `routine` `iters` times, as criterion's `iter_custom` asks, and keeps the
/// per-iteration time under `key`.
pub fn timed(key: &str, iters: u64, mut routine: impl FnMut()) -> Duration {
    let start = Instant::now();
    for _ in 0..iters {
        routine();
    }
    let elapsed = start.elapsed();
    TIMINGS
        .lock()
        .expect("timings lock")
        .entry(key.to_string())
        .or_default()
        .push(elapsed.as_secs_f64() / iters as f64);
    elapsed
}

/// `elements` per second for `key`, from the median of its per-iteration times; `None` if
/// `key` did not run (filtered out).
pub fn rate(key: &str, elements: usize) -> Option<f64> {
    let mut times = TIMINGS.lock().expect("timings lock").get(key)?.clone();
    times.sort_by(f64::total_cmp);
    Some(elements as f64 / times[times.len() / 2])
}

/// A rate for a table cell.
pub fn cell(rate: Option<f64>) -> String {
    rate.map_or("-".to_string(), |v| format!("{v:.0}"))
}

/// A ratio `a / b` for a table cell.
pub fn ratio(a: Option<f64>, b: Option<f64>) -> String {
    match (a, b) {
        (Some(a), Some(b)) => format!("{:.1}x", a / b),
        _ => "-".to_string(),
    }
}

/// Criterion with short, bench-wide defaults that the command line can still override.
pub fn criterion() -> criterion::Criterion {
    criterion::Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(20)
        .configure_from_args()
}

/// Forward multiply-adds of one sample, from the model's layer table: a layer with a
/// `[C, H, W]` output applies each weight at every output position, any other layer once
/// (bias terms count as weights: within ~1%). Also the first layer's share, whose input
/// gradient the backward skips.
pub fn forward_macs<A: gbac::networks::Agent>(model: &A) -> (f64, f64) {
    let rows = model.summary().rows;
    let first = rows.iter().find(|r| r.params > 0).map_or(0.0, layer_macs);
    (rows.iter().map(layer_macs).sum(), first)
}

/// One layer's forward multiply-adds per sample (see [`forward_macs`]).
pub fn layer_macs(r: &gbac::networks::SummaryRow) -> f64 {
    match r.output.as_slice() {
        [_, h, w] => (r.params * h * w) as f64,
        _ => r.params as f64,
    }
}

/// FLOPs of the forward and backward of `samples` samples: 2 per multiply-add; the backward
/// does each layer's weight gradient and every input gradient but the first layer's.
pub fn fwd_bwd_flops<A: gbac::networks::Agent>(model: &A, samples: usize) -> f64 {
    let (macs, first) = forward_macs(model);
    2.0 * (3.0 * macs - first) * samples as f64
}
