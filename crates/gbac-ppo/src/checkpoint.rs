//! Checkpoints: one file holding the model, both optimisers' states, the counters and the
//! config, written atomically (temp file, fsync, rename, fsync of the directory), so a crash
//! at any moment leaves the previous checkpoint whole.
//!
//! The file is `GBACCKPT`, a format version, then seven parts (metadata as JSON, model, main
//! optimiser, location optimiser, env state, rollout state, env wrapper statistics), each as
//! its length (u64, little endian), its bytes and their CRC-32 (u32). Loading verifies every
//! part's checksum and refuses a damaged file with an error naming the file and the part.
//! Version 3 files (six parts, the statistics inside the metadata's JSON) and version 2 files
//! (no checksums) still load.

use std::fs::{self, File};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};

use crate::{PpoError, TrainConfig};

const MAGIC: &[u8; 8] = b"GBACCKPT";
const VERSION: u32 = 4;
/// The last version with six parts (the env statistics inside the metadata); still read.
const VERSION_SIX_PARTS: u32 = 3;
/// The last version without checksums; still read.
const VERSION_UNCHECKED: u32 = 2;
const PARTS: usize = 7;
/// The parts' names, in file order, for error messages.
const PART_NAMES: [&str; PARTS] = [
    "metadata",
    "model weights",
    "main optimiser state",
    "location optimiser state",
    "environment state",
    "rollout state",
    "environment statistics",
];

/// Where a rollout stands between updates: what the next step reads besides the frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RolloutState {
    /// Per env: its current frame starts an episode.
    pub starts: Vec<bool>,
    /// Each LSTM state as `(h, c, [batch, hidden])`, host values.
    pub lstm: Vec<(Vec<f32>, Vec<f32>, [usize; 2])>,
    /// Per env: where its next frame is glimpsed.
    pub location: Vec<[f32; 2]>,
}

/// What a checkpoint records besides the weights and optimiser states.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Updates done.
    pub update: u64,
    /// Environment steps done.
    pub global_step: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Returns of the last (up to) 100 episodes, oldest first.
    pub recent_returns: Vec<f64>,
    /// Lengths of those episodes.
    pub recent_lengths: Vec<u64>,
    /// Best 100-episode average so far.
    pub best_avg_return: Option<f64>,
    /// Seconds of training so far.
    pub elapsed_s: f64,
    /// The run's configuration.
    pub config: TrainConfig,
    /// The observation normaliser's statistics, when the run normalises observations.
    #[serde(default)]
    pub obs_norm: Option<gbac_envs::wrappers::RunningMeanStd>,
    /// The environments' wrapper statistics ([`VecEnv::save_statistics`]: e.g. the return
    /// normaliser's), kept where the games cannot be saved, so a resume that restarts them
    /// keeps its reward scale; where the games are saved their state holds them, and this is
    /// `None` (as where no wrapper keeps any, or the checkpoint predates the field). Written
    /// as a binary part of its own, not in the metadata's JSON (version 3 files kept them
    /// there, as a JSON array of bytes, and still load).
    ///
    /// [`VecEnv::save_statistics`]: gbac_envs::VecEnv::save_statistics
    #[serde(default, skip_serializing)]
    pub env_statistics: Option<Vec<u8>>,
}

/// A checkpoint's parts, in memory.
pub struct Checkpoint {
    /// Counters and config.
    pub meta: CheckpointMeta,
    /// The model's burnpack bytes.
    pub model: Vec<u8>,
    /// The main optimiser's state.
    pub optim_main: Vec<u8>,
    /// The location optimiser's state.
    pub optim_location: Vec<u8>,
    /// The environments' saved state (`VecEnv::save_state`); empty when they cannot save it.
    pub env_state: Vec<u8>,
    /// The rollout position: current start flags and recurrent state (JSON); empty when the
    /// environments' state is not saved.
    pub rollout_state: Vec<u8>,
}

fn err(path: &Path, reason: impl Into<String>) -> PpoError {
    PpoError::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// The model's record as bytes.
pub fn model_bytes<M: Module + Clone>(model: &M) -> Result<Vec<u8>, String> {
    let bytes = model
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| format!("{e:?}"))?;
    Ok(bytes.to_vec())
}

/// Load `bytes` (from [`model_bytes`]) into `model`.
pub fn load_model_bytes<M: Module>(model: M, bytes: Vec<u8>) -> Result<M, String> {
    let record =
        ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| format!("{e:?}"))?;
    model.try_load_record(record).map_err(|e| format!("{e:?}"))
}

impl Checkpoint {
    /// Write atomically to `path`.
    pub fn save(&self, path: &Path) -> Result<(), PpoError> {
        let meta = serde_json::to_vec(&self.meta).map_err(|e| err(path, e.to_string()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let tmp: PathBuf = dir.join(format!(
            ".{}.tmp",
            path.file_name()
                .map_or("checkpoint".into(), |n| n.to_string_lossy())
        ));
        let written = (|| -> std::io::Result<()> {
            let mut f = File::create(&tmp)?;
            f.write_all(MAGIC)?;
            f.write_all(&VERSION.to_le_bytes())?;
            let statistics = self.meta.env_statistics.as_deref().unwrap_or_default();
            for part in [
                &meta[..],
                &self.model,
                &self.optim_main,
                &self.optim_location,
                &self.env_state,
                &self.rollout_state,
                statistics,
            ] {
                f.write_all(&(part.len() as u64).to_le_bytes())?;
                f.write_all(part)?;
                f.write_all(&crc32fast::hash(part).to_le_bytes())?;
            }
            f.sync_all()?;
            drop(f);
            fs::rename(&tmp, path)
        })();
        if let Err(source) = written {
            // Nothing half-written stays behind to hold the space; the previous checkpoint
            // (renamed into place whole) is untouched.
            let _ = fs::remove_file(&tmp);
            return Err(PpoError::CheckpointWrite {
                path: path.to_path_buf(),
                source,
                kept: if path.is_file() {
                    "is unchanged: it is the last good checkpoint"
                } else {
                    "was never written: no checkpoint exists yet"
                },
            });
        }
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    }

    /// Read a checkpoint written by [`save`](Self::save).
    pub fn load(path: &Path) -> Result<Self, PpoError> {
        let (mut file, format) = open_checked(path)?;
        let mut parts = Vec::with_capacity(PARTS);
        for name in &PART_NAMES[..format.parts] {
            parts.push(read_part(&mut file, path, name, format.checked)?);
        }
        let statistics = match format.parts {
            PARTS => Some(parts.pop().expect("all parts")),
            _ => None,
        };
        let rollout_state = parts.pop().expect("all parts");
        let env_state = parts.pop().expect("all parts");
        let optim_location = parts.pop().expect("all parts");
        let optim_main = parts.pop().expect("all parts");
        let model = parts.pop().expect("all parts");
        let mut meta = parse_meta(&parts.pop().expect("all parts"), path)?;
        if let Some(statistics) = statistics {
            meta.env_statistics = (!statistics.is_empty()).then_some(statistics);
        }
        Ok(Self {
            meta,
            model,
            optim_main,
            optim_location,
            env_state,
            rollout_state,
        })
    }

    /// Read only the counters, config and env statistics of a checkpoint, without the
    /// weights, optimiser states and env state (skipped over, unread and unverified).
    pub fn load_meta(path: &Path) -> Result<CheckpointMeta, PpoError> {
        let (mut file, format) = open_checked(path)?;
        let mut meta = parse_meta(
            &read_part(&mut file, path, PART_NAMES[0], format.checked)?,
            path,
        )?;
        if format.parts == PARTS {
            for name in &PART_NAMES[1..PARTS - 1] {
                skip_part(&mut file, path, name, format.checked)?;
            }
            let statistics = read_part(&mut file, path, PART_NAMES[PARTS - 1], format.checked)?;
            meta.env_statistics = (!statistics.is_empty()).then_some(statistics);
        }
        Ok(meta)
    }
}

/// What a checkpoint's version says of its layout.
struct Format {
    /// Its parts carry checksums.
    checked: bool,
    /// How many parts it has.
    parts: usize,
}

/// Opens a checkpoint and checks its magic and version.
fn open_checked(path: &Path) -> Result<(std::io::BufReader<File>, Format), PpoError> {
    let mut file = std::io::BufReader::new(File::open(path).map_err(PpoError::io(path))?);
    let mut header = [0u8; 12];
    if file.read_exact(&mut header).is_err() || &header[..8] != MAGIC {
        return Err(err(path, "not a gbac checkpoint (bad magic)"));
    }
    let version = u32::from_le_bytes(header[8..12].try_into().expect("4 bytes"));
    let format = |checked, parts| Ok((file, Format { checked, parts }));
    match version {
        VERSION => format(true, PARTS),
        VERSION_SIX_PARTS => format(true, PARTS - 1),
        VERSION_UNCHECKED => format(false, PARTS - 1),
        _ => Err(err(
            path,
            format!("format version {version}, this gbac reads {VERSION_UNCHECKED} to {VERSION}"),
        )),
    }
}

/// Reads one length-prefixed part (`name` for errors) and, when `checked`, verifies its
/// CRC-32.
fn read_part(
    file: &mut impl Read,
    path: &Path,
    name: &str,
    checked: bool,
) -> Result<Vec<u8>, PpoError> {
    let truncated = || err(path, format!("truncated in its {name}"));
    let mut len = [0u8; 8];
    file.read_exact(&mut len).map_err(|_| truncated())?;
    let len = u64::from_le_bytes(len);
    let mut part = Vec::new();
    file.take(len)
        .read_to_end(&mut part)
        .map_err(PpoError::io(path))?;
    if part.len() as u64 != len {
        return Err(truncated());
    }
    if checked {
        let mut crc = [0u8; 4];
        file.read_exact(&mut crc).map_err(|_| truncated())?;
        let (want, got) = (u32::from_le_bytes(crc), crc32fast::hash(&part));
        if want != got {
            return Err(err(
                path,
                format!(
                    "its {name} is damaged (checksum {got:08x}, written as {want:08x}); \
                     resume from another copy, or start the run again"
                ),
            ));
        }
    }
    Ok(part)
}

/// Skips one length-prefixed part (`name` for errors) and its checksum, without reading it.
fn skip_part(
    file: &mut std::io::BufReader<File>,
    path: &Path,
    name: &str,
    checked: bool,
) -> Result<(), PpoError> {
    let truncated = || err(path, format!("truncated in its {name}"));
    let mut len = [0u8; 8];
    file.read_exact(&mut len).map_err(|_| truncated())?;
    let skip = u64::from_le_bytes(len) + if checked { 4 } else { 0 };
    let skip = i64::try_from(skip).map_err(|_| truncated())?;
    file.seek_relative(skip).map_err(PpoError::io(path))?;
    Ok(())
}

fn parse_meta(bytes: &[u8], path: &Path) -> Result<CheckpointMeta, PpoError> {
    let meta: CheckpointMeta =
        serde_json::from_slice(bytes).map_err(|e| err(path, format!("metadata: {e}")))?;
    meta.check()
        .map_err(|e| err(path, format!("metadata: {e}")))?;
    Ok(meta)
}

impl CheckpointMeta {
    /// Checks that the counters agree with each other and with the config: every update
    /// is one whole rollout of `num_envs x num_steps` steps, the episode history is no longer
    /// than 100 and than the episodes finished.
    ///
    /// # Errors
    /// A message saying which counters disagree.
    pub fn check(&self) -> Result<(), String> {
        let batch = self.config.batch_size() as u64;
        if self.update.checked_mul(batch) != Some(self.global_step) {
            return Err(format!(
                "{} updates of {batch} steps are not the recorded {} steps",
                self.update, self.global_step
            ));
        }
        let recent = self.recent_returns.len();
        if recent != self.recent_lengths.len() {
            return Err(format!(
                "{recent} recent returns but {} recent lengths",
                self.recent_lengths.len()
            ));
        }
        if recent > 100 || recent as u64 > self.episodes {
            return Err(format!(
                "{recent} recent episodes of {} finished (at most 100)",
                self.episodes
            ));
        }
        if !self.elapsed_s.is_finite() || self.elapsed_s < 0.0 {
            return Err(format!("elapsed time {}", self.elapsed_s));
        }
        Ok(())
    }
}
