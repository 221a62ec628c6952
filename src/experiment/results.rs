//! What a tested run's `results.json` holds, and the statistics over runs: the types the
//! test protocol ([`super::evaluate`](super::Experiment::evaluate)) writes and the report
//! reads, so that neither depends on the other.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::Result;

/// The numbers of one run, as `results.json` holds them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Results {
    /// Game name (`pong`, ...).
    pub game: String,
    /// Environment id.
    pub env_id: String,
    /// Model name (`gbac`, ...).
    pub algo: String,
    /// Glimpse patches (models with glimpses).
    pub patches: Option<usize>,
    /// Glimpse size (models with glimpses).
    pub glimpse: Option<usize>,
    /// The run's seed.
    pub seed: u64,
    /// Best 100-episode training average (the checkpoint tested).
    pub train_max_avg: Option<f64>,
    /// Mean test return.
    pub test_mean: f64,
    /// Standard deviation of the test returns.
    pub test_std: f64,
    /// Test episodes.
    pub test_episodes: usize,
    /// Which checkpoint was tested (`best.ckpt`, or `latest.ckpt` before any best).
    pub checkpoint: String,
    /// Environment steps trained.
    pub steps: u64,
    /// Seconds of training.
    pub wall_time_s: f64,
    /// Training environment steps per second.
    pub steps_per_s: f64,
    /// Parameters of the model.
    pub parameters: usize,
    /// Pixels the model reads per step.
    pub pixels_per_step: usize,
}

/// The file results are written to.
pub const RESULTS_FILE: &str = "results.json";

impl Results {
    /// Reads a run directory's results.
    ///
    /// # Errors
    /// When the file is missing or unreadable.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(RESULTS_FILE);
        let text = std::fs::read_to_string(&path)
            .map_err(|e| format!("{}: {e} (evaluate the run first)", path.display()))?;
        Ok(serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?)
    }
}

/// Mean and (population) standard deviation.
#[cfg(feature = "runner")]
pub(crate) fn mean_std(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}
