//! Trained agents to hand around: a run's `best.ckpt` without optimiser or game state, its
//! `experiment.json`, and a `SHA256SUMS` file (`sha256sum -c SHA256SUMS` checks it without
//! gbac), in a folder of their own. `export` writes one from a run directory; `eval
//! --pretrained` tests the one this repository ships for a game, after checking its sums.
//!
//! ```no_run
//! use gbac::experiment::pretrained;
//!
//! # fn main() -> gbac::experiment::Result<()> {
//! let agent = std::path::Path::new("assets/pretrained/catch");
//! pretrained::export("runs/catch-gbac-2p12-s1".as_ref(), agent)?;
//! pretrained::verify(agent)?; // what `eval --pretrained` does before it loads the weights
//! # Ok(())
//! # }
//! ```

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use super::{EXPERIMENT_FILE, Experiment, Game, Result};
use gbac_ppo::{Checkpoint, RunDir};

/// The sums file of an exported agent.
pub const SUMS_FILE: &str = "SHA256SUMS";
/// An exported agent's weights.
pub const WEIGHTS_FILE: &str = "best.ckpt";
/// The largest weights file `export` writes: what a repository can carry without LFS.
pub const MAX_WEIGHTS_BYTES: u64 = 10 << 20;

/// Where this checkout keeps the pretrained agent of `game`: `assets/pretrained/<game>`
/// beside the manifest that `cargo run` or `cargo test` names at run time
/// (`CARGO_MANIFEST_DIR`), else beside the one the binary was built from. The run-time
/// one comes first because a binary built in one copy of the repository and found fresh
/// by cargo in another (a shared target directory) would otherwise look in the first.
///
/// ```
/// use gbac::experiment::{Game, pretrained};
///
/// let dir = pretrained::shipped(Game::Pong);
/// assert!(dir.ends_with("assets/pretrained/pong"));
/// ```
pub fn shipped(game: Game) -> PathBuf {
    let root = std::env::var_os("CARGO_MANIFEST_DIR")
        .map_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")), PathBuf::from);
    root.join("assets").join("pretrained").join(game.name())
}

fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    digest.iter().fold(String::with_capacity(64), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

/// Writes the agent of run directory `run_dir` into `out`: its `experiment.json`, its
/// `best.ckpt` with the weights, counters and normaliser statistics alone (no optimiser,
/// game or rollout state), and `SHA256SUMS`. Returns the weights' size in bytes.
///
/// # Errors
/// `run_dir` is not a run or has no `best.ckpt`; weights over [`MAX_WEIGHTS_BYTES`]; I/O.
pub fn export(run_dir: &Path, out: &Path) -> Result<u64> {
    let exp = Experiment::load(run_dir)?;
    let best = RunDir::new(run_dir).best();
    if !best.is_file() {
        return Err(format!(
            "{} has no best.ckpt to export: train it until it has a 100-episode average",
            run_dir.display()
        )
        .into());
    }
    let mut ckpt = Checkpoint::load(&best)?;
    ckpt.optim_main.clear();
    ckpt.optim_location.clear();
    ckpt.env_state.clear();
    ckpt.rollout_state.clear();
    ckpt.meta.env_statistics = None;
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    exp.save(out)?;
    let weights = out.join(WEIGHTS_FILE);
    ckpt.save(&weights)?;
    let size = std::fs::metadata(&weights)?.len();
    if size > MAX_WEIGHTS_BYTES {
        std::fs::remove_file(&weights)?;
        return Err(format!(
            "{}'s weights take {size} bytes, over the {MAX_WEIGHTS_BYTES} a pretrained agent \
             may (a repository carries it without LFS)",
            run_dir.display()
        )
        .into());
    }
    let mut sums = String::new();
    for file in [EXPERIMENT_FILE, WEIGHTS_FILE] {
        let bytes = std::fs::read(out.join(file))?;
        let _ = writeln!(sums, "{}  {file}", sha256_hex(&bytes));
    }
    std::fs::write(out.join(SUMS_FILE), sums)?;
    Ok(size)
}

/// Checks an exported agent's files against its `SHA256SUMS`.
///
/// # Errors
/// A missing sums file or listed file, or a file whose sum differs (named, with both sums:
/// a damaged copy, or a Git LFS pointer in place of the weights).
pub fn verify(dir: &Path) -> Result<()> {
    let sums_path = dir.join(SUMS_FILE);
    let sums = std::fs::read_to_string(&sums_path).map_err(|e| {
        format!(
            "{}: {e}: not an exported agent (export one with `export --run-dir RUN --out {}`)",
            sums_path.display(),
            dir.display()
        )
    })?;
    let mut checked = Vec::new();
    for line in sums.lines().filter(|l| !l.trim().is_empty()) {
        let (want, file) = line
            .split_once("  ")
            .ok_or_else(|| format!("{}: not a sums line: {line:?}", sums_path.display()))?;
        let path = dir.join(file);
        let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let got = sha256_hex(&bytes);
        if got != want {
            return Err(format!(
                "{}: its SHA-256 is {got}, {SUMS_FILE} says {want}: the file is damaged or not \
                 the exported one (a Git LFS pointer, a partial download); fetch it again",
                path.display()
            )
            .into());
        }
        checked.push(file.to_string());
    }
    for needed in [EXPERIMENT_FILE, WEIGHTS_FILE] {
        if !checked.iter().any(|f| f == needed) {
            return Err(format!("{} does not list {needed}", sums_path.display()).into());
        }
    }
    Ok(())
}
