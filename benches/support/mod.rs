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
