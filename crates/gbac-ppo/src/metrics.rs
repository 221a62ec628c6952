//! Per-update metrics with CleanRL's names, appended to `metrics.jsonl` as they come, and
//! finished episodes to `episodes.jsonl`.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::PpoError;
use crate::update::UpdateStats;

/// One update's line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Update index (1-based).
    pub update: u64,
    /// Environment steps so far.
    pub global_step: u64,
    /// Mean return of the episodes that finished during this update.
    #[serde(rename = "charts/episodic_return")]
    pub episodic_return: Option<f64>,
    /// Mean length of those episodes.
    #[serde(rename = "charts/episodic_length")]
    pub episodic_length: Option<f64>,
    /// Mean return of the last 100 episodes.
    #[serde(rename = "charts/avg_return_last_100")]
    pub avg_return_last_100: Option<f64>,
    /// Environment steps per second since the run (or resume) began.
    #[serde(rename = "charts/SPS")]
    pub sps: f64,
    /// The action learning rate of this update.
    #[serde(rename = "charts/learning_rate")]
    pub learning_rate: f64,
    /// Value loss.
    #[serde(rename = "losses/value_loss")]
    pub value_loss: f64,
    /// Action policy loss.
    #[serde(rename = "losses/policy_loss")]
    pub policy_loss: f64,
    /// Location policy loss.
    #[serde(rename = "losses/loc_loss")]
    pub loc_loss: f64,
    /// Action entropy.
    #[serde(rename = "losses/action_entropy")]
    pub action_entropy: f64,
    /// Location entropy.
    #[serde(rename = "losses/loc_entropy")]
    pub loc_entropy: f64,
    /// Action approximate KL.
    #[serde(rename = "losses/action_approx_kl")]
    pub action_approx_kl: f64,
    /// Location approximate KL.
    #[serde(rename = "losses/loc_approx_kl")]
    pub loc_approx_kl: f64,
    /// Action clip fraction.
    #[serde(rename = "losses/action_clipfrac")]
    pub action_clipfrac: f64,
    /// Location clip fraction.
    #[serde(rename = "losses/loc_clipfrac")]
    pub loc_clipfrac: f64,
    /// Explained variance of the values over the rollout's returns (NaN when the returns
    /// are constant, written as `null`).
    #[serde(rename = "losses/explained_variance", deserialize_with = "nan_if_null")]
    pub explained_variance: f64,
    /// Global gradient norm before clipping (mean over minibatches).
    #[serde(rename = "losses/grad_norm")]
    pub grad_norm: f64,
    /// Norm of the action, critic and glimpse parameters' gradient before clipping.
    #[serde(rename = "losses/grad_norm_main", default)]
    pub grad_norm_main: f64,
    /// Norm of the location parameters' gradient before clipping.
    #[serde(rename = "losses/grad_norm_location", default)]
    pub grad_norm_location: f64,
    /// Fraction of the rollout's chosen locations that the location loss used (the others
    /// were chosen on an episode's last step and never glimpsed).
    #[serde(rename = "losses/loc_used_frac", default)]
    pub loc_used_frac: f64,
    /// Mean and standard deviation of the glimpse rows and columns of the rollout
    /// (`[row mean, row std, col mean, col std]`), for models with a retina.
    #[serde(
        rename = "charts/glimpse_location",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub glimpse_location: Option<[f64; 4]>,
    /// The location policy's sigma `[row, col]` after this update (fixed, or learned with
    /// `learn_location_sigma`), for models with a location policy.
    #[serde(
        rename = "charts/location_sigma",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub location_sigma: Option<[f64; 2]>,
    /// What a [`Trainer::with_probe`](crate::Trainer::with_probe) measured on the rollout.
    #[serde(rename = "probe", default, skip_serializing_if = "BTreeMap::is_empty")]
    pub probe: BTreeMap<String, f64>,
    /// Seconds this update spent stepping the environments.
    #[serde(rename = "perf/env_s")]
    pub env_s: f64,
    /// Seconds spent in rollout inference (retina, networks, sampling, bootstrap values).
    #[serde(rename = "perf/inference_s")]
    pub inference_s: f64,
    /// Seconds spent in the PPO update (all epochs and minibatches).
    #[serde(rename = "perf/update_s")]
    pub update_s: f64,
    /// The learner's average cores during the update: this process's CPU time (all its
    /// threads, user and system) over the update's wall time. The environments' worker
    /// processes are not in it, and in-process environment threads are idle during the
    /// update. Absent where the platform has no process CPU clock (non-Unix) and in runs
    /// written before it was recorded.
    #[serde(
        rename = "perf/update_cores",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub update_cores: Option<f64>,
    /// When the update finished, in seconds since the Unix epoch (TensorBoard's wall time;
    /// absent in runs written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_time: Option<f64>,
}

/// JSON has no NaN: serde_json writes it as `null`, which reads back as NaN here (a line
/// with a NaN explained variance would otherwise not read back at all).
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl Metrics {
    pub(crate) fn from_stats(update: u64, global_step: u64, s: &UpdateStats) -> Self {
        Self {
            update,
            global_step,
            episodic_return: None,
            episodic_length: None,
            avg_return_last_100: None,
            sps: 0.0,
            learning_rate: 0.0,
            value_loss: s.value_loss,
            policy_loss: s.policy_loss,
            loc_loss: s.loc_loss,
            action_entropy: s.action_entropy,
            loc_entropy: s.loc_entropy,
            action_approx_kl: s.action_approx_kl,
            loc_approx_kl: s.loc_approx_kl,
            action_clipfrac: s.action_clipfrac,
            loc_clipfrac: s.loc_clipfrac,
            explained_variance: 0.0,
            grad_norm: s.grad_norm,
            grad_norm_main: s.grad_norm_main,
            grad_norm_location: s.grad_norm_location,
            loc_used_frac: s.loc_used_frac,
            glimpse_location: None,
            location_sigma: None,
            probe: BTreeMap::new(),
            env_s: 0.0,
            inference_s: 0.0,
            update_s: 0.0,
            update_cores: None,
            wall_time: None,
        }
    }

    /// The names of [`glimpse_location`](Self::glimpse_location)'s four values, as
    /// [`scalars`](Self::scalars) tags them (under `charts/glimpse_location/`).
    pub const GLIMPSE_LOCATION_NAMES: [&'static str; 4] =
        ["row_mean", "row_std", "col_mean", "col_std"];

    /// The names of [`location_sigma`](Self::location_sigma)'s two values, as
    /// [`scalars`](Self::scalars) tags them (under `charts/location_sigma/`).
    pub const LOCATION_SIGMA_NAMES: [&'static str; 2] = ["row", "col"];

    /// Every value of this update's `metrics.jsonl` line as a named scalar, under the line's
    /// own names (`charts/SPS`, `losses/value_loss`, `perf/env_s`, ...), the glimpse
    /// location's four as `charts/glimpse_location/row_mean` etc., the location sigma's two
    /// as `charts/location_sigma/row` and `charts/location_sigma/col`, and the probes' as
    /// `probe/<name>`; what the line leaves out (no episode finished, a NaN) is left out.
    /// The counters `update` and `global_step` (the x axis) and `wall_time` are not scalars.
    ///
    /// ```
    /// # let line = r#"{"update":1,"global_step":256,"charts/episodic_return":null,"charts/episodic_length":null,"charts/avg_return_last_100":null,"charts/SPS":900.0,"charts/learning_rate":0.001,"losses/value_loss":0.5,"losses/policy_loss":0.0,"losses/loc_loss":0.0,"losses/action_entropy":1.0,"losses/loc_entropy":0.0,"losses/action_approx_kl":0.0,"losses/loc_approx_kl":0.0,"losses/action_clipfrac":0.0,"losses/loc_clipfrac":0.0,"losses/explained_variance":null,"losses/grad_norm":0.1,"perf/env_s":0.1,"perf/inference_s":0.1,"perf/update_s":0.1,"charts/glimpse_location":[0.0,0.5,0.0,0.5]}"#;
    /// let m: gbac_ppo::Metrics = serde_json::from_str(line).unwrap();
    /// let scalars = m.scalars();
    /// assert!(scalars.contains(&("charts/SPS".into(), 900.0)));
    /// assert!(scalars.contains(&("charts/glimpse_location/row_std".into(), 0.5)));
    /// assert!(!scalars.iter().any(|(tag, _)| tag == "charts/episodic_return"));
    /// ```
    pub fn scalars(&self) -> Vec<(String, f64)> {
        let serde_json::Value::Object(map) = serde_json::to_value(self).expect("metrics serialise")
        else {
            unreachable!("metrics serialise to an object")
        };
        let mut out = Vec::with_capacity(map.len() + 4);
        for (name, value) in map {
            match value {
                _ if matches!(name.as_str(), "update" | "global_step" | "wall_time") => {}
                serde_json::Value::Number(n) => out.extend(n.as_f64().map(|v| (name, v))),
                serde_json::Value::Array(values) => {
                    for (i, v) in values.iter().enumerate() {
                        let part = match name.as_str() {
                            "charts/glimpse_location" => Self::GLIMPSE_LOCATION_NAMES.get(i),
                            "charts/location_sigma" => Self::LOCATION_SIGMA_NAMES.get(i),
                            _ => None,
                        }
                        .map_or(i.to_string(), |s| (*s).to_owned());
                        out.extend(v.as_f64().map(|v| (format!("{name}/{part}"), v)));
                    }
                }
                serde_json::Value::Object(values) => {
                    for (key, v) in values {
                        out.extend(v.as_f64().map(|v| (format!("{name}/{key}"), v)));
                    }
                }
                _ => {}
            }
        }
        out
    }
}

/// One finished episode's line of `episodes.jsonl`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Environment steps when it finished.
    pub global_step: u64,
    /// Its return (the whole game's, from the episode statistics wrapper).
    pub episodic_return: f64,
    /// Its length.
    pub episodic_length: u64,
}

/// An append-only JSON-lines file, flushed after every line so a crash loses nothing written.
pub(crate) struct JsonLines {
    out: BufWriter<File>,
    path: std::path::PathBuf,
}

impl JsonLines {
    /// Opens `path` for appending; lines a crash cut short are removed first (see
    /// [`cut_back`]), so the next record does not fuse with one.
    pub(crate) fn append(path: &Path) -> Result<Self, PpoError> {
        let cut = cut_back(path, |_: &serde_json::Value| true)?;
        if cut.unreadable > 0 {
            eprintln!(
                "{}: removed {} unreadable line(s) (cut short by a crash?)",
                path.display(),
                cut.unreadable
            );
        }
        let f = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(PpoError::io(path))?;
        Ok(Self {
            out: BufWriter::new(f),
            path: path.to_path_buf(),
        })
    }

    pub(crate) fn write<T: Serialize>(&mut self, value: &T) -> Result<(), PpoError> {
        let line = serde_json::to_string(value).expect("metrics serialise");
        writeln!(self.out, "{line}")
            .and_then(|()| self.out.flush())
            .map_err(PpoError::io(&self.path))
    }
}

/// Reads a JSON-lines file: the records that parse, and how many non-empty lines did not
/// (a line cut short by a crash, a foreign line).
///
/// ```
/// # let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("episodes.jsonl");
/// std::fs::write(&path, "{\"global_step\":8,\"episodic_return\":1.0,\"episodic_length\":8}\n{\"glob").unwrap();
/// let (episodes, skipped) = gbac_ppo::read_json_lines::<gbac_ppo::EpisodeRecord>(&path).unwrap();
/// assert_eq!((episodes.len(), skipped), (1, 1));
/// ```
///
/// # Errors
/// The file cannot be read.
pub fn read_json_lines<T: DeserializeOwned>(path: &Path) -> Result<(Vec<T>, usize), PpoError> {
    let text = std::fs::read_to_string(path).map_err(PpoError::io(path))?;
    let mut skipped = 0;
    let records = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .filter_map(|l| {
            let r = serde_json::from_str(l).ok();
            skipped += usize::from(r.is_none());
            r
        })
        .collect();
    Ok((records, skipped))
}

/// What [`cut_back`] removed from a log.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct CutBack {
    /// Records after the checkpoint (written by an update it does not hold).
    pub after: usize,
    /// Lines that did not parse.
    pub unreadable: usize,
}

/// Rewrites the JSON-lines log `path` (atomically, and only when anything changes) with the
/// records `keep` accepts, in order, each ending with a newline, dropping unreadable lines; a
/// missing file is left missing.
pub(crate) fn cut_back<T: DeserializeOwned>(
    path: &Path,
    keep: impl Fn(&T) -> bool,
) -> Result<CutBack, PpoError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(CutBack::default()),
        Err(e) => return Err(PpoError::io(path)(e)),
    };
    let mut cut = CutBack::default();
    let mut out = String::with_capacity(text.len());
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        match serde_json::from_str::<T>(line) {
            Ok(r) if keep(&r) => {
                // Every kept record ends with a newline, one whose newline was lost too.
                out.push_str(line);
                out.push('\n');
            }
            Ok(_) => cut.after += 1,
            Err(_) => cut.unreadable += 1,
        }
    }
    if out != text {
        let tmp = path.with_extension("jsonl.tmp");
        std::fs::write(&tmp, out)
            .and_then(|()| std::fs::rename(&tmp, path))
            .map_err(PpoError::io(path))?;
    }
    Ok(cut)
}

/// Explained variance `1 - Var(returns - values) / Var(returns)` (NaN when returns are constant).
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f64 {
    fn variance(x: impl Iterator<Item = f64> + Clone) -> f64 {
        let n = x.clone().count() as f64;
        let mean = x.clone().sum::<f64>() / n;
        x.map(|a| (a - mean).powi(2)).sum::<f64>() / n
    }
    let var_y = variance(returns.iter().map(|&r| f64::from(r)));
    if var_y == 0.0 {
        return f64::NAN;
    }
    let residuals = returns
        .iter()
        .zip(values)
        .map(|(&r, &v)| f64::from(r) - f64::from(v));
    1.0 - variance(residuals) / var_y
}

/// `[row mean, row std, col mean, col std]` of `locations` (population std); `None` when
/// there are none.
pub(crate) fn location_moments(locations: &[[f32; 2]]) -> Option<[f64; 4]> {
    if locations.is_empty() {
        return None;
    }
    let n = locations.len() as f64;
    let moments = |d: usize| {
        let mean = locations.iter().map(|l| f64::from(l[d])).sum::<f64>() / n;
        let var = locations
            .iter()
            .map(|l| (f64::from(l[d]) - mean).powi(2))
            .sum::<f64>()
            / n;
        (mean, var.sqrt())
    };
    let ((rm, rs), (cm, cs)) = (moments(0), moments(1));
    Some([rm, rs, cm, cs])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn explained_variance_by_hand() {
        let returns = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(explained_variance(&returns, &returns), 1.0);
        assert_eq!(explained_variance(&[0.0; 4], &returns), 0.0);
        // Residuals [0.5, -0.5, 0.5, -0.5]: variance 0.25 against 1.25.
        let values = [0.5, 2.5, 2.5, 4.5];
        assert!((explained_variance(&values, &returns) - 0.8).abs() < 1e-12);
        assert!(explained_variance(&[1.0, 2.0], &[3.0, 3.0]).is_nan());
    }

    #[test]
    fn a_nan_explained_variance_reads_back() {
        let mut m = Metrics::from_stats(3, 96, &UpdateStats::default());
        m.explained_variance = f64::NAN;
        let line = serde_json::to_string(&m).unwrap();
        assert!(
            line.contains("\"losses/explained_variance\":null"),
            "{line}"
        );
        let back: Metrics = serde_json::from_str(&line).unwrap();
        assert!(back.explained_variance.is_nan());
        assert!(
            !back
                .scalars()
                .iter()
                .any(|(t, _)| t == "losses/explained_variance")
        );
    }

    /// A metrics line reads back the very f64 it wrote, also where serde_json's default
    /// parser lands one ulp off (it reads 1.0002103270784595 as 1.0002103270784597).
    #[test]
    fn metrics_read_back_the_exact_values_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.jsonl");
        let mut m = Metrics::from_stats(3, 96, &UpdateStats::default());
        m.location_sigma = Some([1.000_178_911_864_427_8, 1.000_210_327_078_459_5]);
        m.explained_variance = 1.000_210_327_078_459_5;
        let mut out = JsonLines::append(&path).unwrap();
        out.write(&m).unwrap();
        drop(out);
        let (lines, bad) = read_json_lines::<Metrics>(&path).unwrap();
        assert_eq!(bad, 0);
        let bits = |s: [f64; 2]| s.map(f64::to_bits);
        assert_eq!(
            bits(lines[0].location_sigma.unwrap()),
            bits(m.location_sigma.unwrap())
        );
        assert_eq!(
            lines[0].explained_variance.to_bits(),
            m.explained_variance.to_bits()
        );
    }

    #[test]
    fn location_moments_by_hand() {
        assert_eq!(super::location_moments(&[]), None);
        let m = super::location_moments(&[[0.5, -1.0], [-0.5, 1.0]]).unwrap();
        assert_eq!(m, [0.0, 0.5, 0.0, 1.0]);
    }
}
