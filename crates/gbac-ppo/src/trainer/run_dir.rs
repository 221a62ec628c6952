//! The files of a run directory, `config.json`, and cutting the logs back to a checkpoint.

use std::path::{Path, PathBuf};

use crate::metrics::{EpisodeRecord, Metrics, cut_back};
use crate::{PpoError, TrainConfig};

/// The files of a run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    pub(super) root: PathBuf,
}

impl RunDir {
    /// The files of the run directory `root` (nothing is created).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The directory.
    pub fn root(&self) -> &Path {
        &self.root
    }
    /// `config.json`: the training configuration.
    pub fn config(&self) -> PathBuf {
        self.root.join("config.json")
    }
    /// `metrics.jsonl`: one line per update.
    pub fn metrics(&self) -> PathBuf {
        self.root.join("metrics.jsonl")
    }
    /// `episodes.jsonl`: one line per finished episode.
    pub fn episodes(&self) -> PathBuf {
        self.root.join("episodes.jsonl")
    }
    /// `latest.ckpt`: the last update's checkpoint.
    pub fn latest(&self) -> PathBuf {
        self.root.join("latest.ckpt")
    }
    /// `best.ckpt`: the model and counters at the best 100-episode average return (what a
    /// test reads; no optimiser or env state: a run resumes from `latest.ckpt`).
    pub fn best(&self) -> PathBuf {
        self.root.join("best.ckpt")
    }
}

/// Writes `config.json`.
pub(super) fn write_config(run: &RunDir, config: &TrainConfig) -> Result<(), PpoError> {
    let json = serde_json::to_string_pretty(config).expect("config serialises");
    std::fs::write(run.config(), json).map_err(PpoError::io(run.config()))
}

/// Cuts `metrics.jsonl` and `episodes.jsonl` back to what the checkpoint at `update`
/// (`global_step`) holds: the updates after it are redone on resume and would write their
/// lines twice. Unreadable lines (cut short by a crash) go too. Says what it removed.
pub(super) fn cut_logs_back(run: &RunDir, update: u64, global_step: u64) -> Result<(), PpoError> {
    let metrics = cut_back(&run.metrics(), |m: &Metrics| m.update <= update)?;
    let episodes = cut_back(&run.episodes(), |e: &EpisodeRecord| {
        e.global_step <= global_step
    })?;
    for (cut, path, what) in [
        (metrics, run.metrics(), "update lines"),
        (episodes, run.episodes(), "episode lines"),
    ] {
        if cut.after > 0 || cut.unreadable > 0 {
            eprintln!(
                "resume: {} cut back to the checkpoint's update {update}: {} {what} after it \
                 removed (they are redone), {} unreadable lines removed",
                path.display(),
                cut.after,
                cut.unreadable
            );
        }
    }
    Ok(())
}
