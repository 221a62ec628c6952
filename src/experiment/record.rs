//! A finished run's record: the files of its run directory that `report` reads, without
//! its checkpoints, small enough to keep in a repository (a 15M-step Pong run's is well
//! under a megabyte). A results table can then be written again by `report` after the run
//! directories are gone, and gather seeds that trained on different machines.
//!
//! A record holds `experiment.json`, `results.json` (the test), `episodes.jsonl` (the
//! training episodes: `report`'s curves) and, where the run has them, `heatmap.png` and
//! `starts.jsonl` (which CPU trained which steps).
//!
//! ```no_run
//! use gbac::experiment::record;
//!
//! # fn main() -> gbac::experiment::Result<()> {
//! let kept = std::path::Path::new("docs/results/runs/pong-gbac-3p40-s1");
//! record::write("runs/pong-gbac-3p40-s1".as_ref(), kept)?;
//! // later, anywhere: `cargo run --release --example pong -- report docs/results/runs/*`
//! # Ok(())
//! # }
//! ```

use std::path::Path;

use super::results::RESULTS_FILE;
use super::{EXPERIMENT_FILE, Experiment, Result, Results};
use gbac_ppo::RunDir;

/// The files a record holds.
pub const RECORD_FILES: [&str; 3] = [EXPERIMENT_FILE, RESULTS_FILE, "episodes.jsonl"];
/// The files a record holds where the run has them.
pub const RECORD_FILES_IF_ANY: [&str; 2] = ["heatmap.png", super::starts::STARTS_FILE];

/// Writes the record of the tested run in `run_dir` into `out` (created if missing; its
/// record files are replaced, and an optional one the run lacks is removed) and returns the
/// bytes written.
///
/// # Errors
/// `run_dir` is not a run, or not tested (no `results.json`), or has no `episodes.jsonl`;
/// `out` is `run_dir`; I/O, with the path.
pub fn write(run_dir: &Path, out: &Path) -> Result<u64> {
    let exp = Experiment::load(run_dir)?;
    let results = Results::load(run_dir).map_err(|e| {
        format!(
            "{}: only a tested run is recorded ({e}); test it with `eval --run-dir {}`",
            run_dir.display(),
            run_dir.display()
        )
    })?;
    let episodes = RunDir::new(run_dir).episodes();
    if !episodes.is_file() {
        return Err(format!(
            "{} has no training episodes to record ({} is missing)",
            run_dir.display(),
            episodes.display()
        )
        .into());
    }
    if let (Ok(a), Ok(b)) = (run_dir.canonicalize(), out.canonicalize())
        && a == b
    {
        return Err(format!(
            "{} is the run itself: give --out another folder",
            out.display()
        )
        .into());
    }
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let mut bytes = 0;
    for (file, optional) in RECORD_FILES
        .iter()
        .map(|f| (f, false))
        .chain(RECORD_FILES_IF_ANY.iter().map(|f| (f, true)))
    {
        let src = run_dir.join(file);
        let dst = out.join(file);
        if optional && !src.is_file() {
            // An older record's file that this run lacks would be read as this run's.
            if dst.is_file() {
                std::fs::remove_file(&dst)
                    .map_err(|e| format!("cannot remove {}: {e}", dst.display()))?;
            }
            continue;
        }
        // Through a temp file and a rename: a record is never half written.
        let tmp = out.join(format!(".{file}.tmp"));
        bytes += std::fs::copy(&src, &tmp)
            .map_err(|e| format!("cannot copy {} to {}: {e}", src.display(), tmp.display()))?;
        std::fs::rename(&tmp, &dst).map_err(|e| format!("cannot write {}: {e}", dst.display()))?;
    }
    debug_assert_eq!(Experiment::load(out)?, exp);
    debug_assert_eq!(Results::load(out)?, results);
    Ok(bytes)
}
