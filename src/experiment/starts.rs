//! Where a run trained: `starts.jsonl` in its run directory, one line per start and resume
//! (the step it started from, the CPU, the vector instructions its kernels use, the binary).
//! A run repeats bit for bit on the kind of CPU it trained on and becomes another draw on
//! another kind (docs/ppo.md, reproducibility), so a run resumed on other machines says which
//! kind trained which steps; `report` lists it per run.
//!
//! ```
//! use gbac::experiment::starts::{Start, segments};
//!
//! let mut first = Start::here(0);
//! first.simd = "AVX2".into();
//! let mut resumed = first.clone();
//! resumed.global_step = 3_000_000;
//! resumed.simd = "AVX-512".into();
//! let trained = segments(&[first, resumed], 15_000_000);
//! assert_eq!((trained[0].to, trained[1].from, trained[1].to), (3_000_000, 3_000_000, 15_000_000));
//! ```

use std::io::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::Result;

/// The file of a run's starts.
pub const STARTS_FILE: &str = "starts.jsonl";

/// One start or resume of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Start {
    /// The environment step it started from (0 for a new run, the checkpoint's on resume).
    pub global_step: u64,
    /// When, in seconds since the Unix epoch.
    pub unix_time: u64,
    /// The CPU (`/proc/cpuinfo`'s model name, family and model where it has them).
    pub cpu: String,
    /// The widest vector instructions of the CPU that the kernels use: `AVX-512`, `AVX2`,
    /// `SSE2`, `NEON` or `scalar`.
    pub simd: String,
    /// The file name of the program that trained.
    pub binary: String,
    /// gbac's version.
    pub version: String,
}

impl Start {
    /// A start from `global_step` on this machine, now.
    pub fn here(global_step: u64) -> Self {
        Self {
            global_step,
            unix_time: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
            cpu: cpu_name(),
            simd: simd().into(),
            binary: std::env::current_exe()
                .ok()
                .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                .unwrap_or_default(),
            version: env!("CARGO_PKG_VERSION").into(),
        }
    }
}

/// The widest vector instructions this CPU gives the kernels.
fn simd() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx512f") {
            "AVX-512"
        } else if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            "AVX2"
        } else {
            "SSE2"
        }
    }
    #[cfg(target_arch = "aarch64")]
    {
        "NEON"
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        "scalar"
    }
}

/// `/proc/cpuinfo`'s first model name with its family and model (`AMD EPYC, family 25
/// model 1`), else the architecture's name.
fn cpu_name() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |key: &str| {
        info.lines()
            .filter_map(|l| l.split_once(':'))
            .find(|(k, _)| k.trim() == key)
            .map(|(_, v)| v.trim().to_owned())
    };
    match (field("model name"), field("cpu family"), field("model")) {
        (Some(name), Some(family), Some(model)) => {
            format!("{name}, family {family} model {model}")
        }
        (Some(name), ..) => name,
        _ => std::env::consts::ARCH.into(),
    }
}

/// Appends `start` to `dir`'s `starts.jsonl`.
///
/// # Errors
/// I/O, with the path.
pub fn append(dir: &Path, start: &Start) -> Result<()> {
    let path = dir.join(STARTS_FILE);
    let mut line = serde_json::to_string(start)?;
    line.push('\n');
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .and_then(|mut f| f.write_all(line.as_bytes()))
        .map_err(|e| format!("cannot write {}: {e}", path.display()).into())
}

/// `dir`'s starts, oldest first (none where the run predates the file).
///
/// # Errors
/// An unreadable file, with the path (unparsable lines are skipped with a warning).
pub fn read(dir: &Path) -> Result<Vec<Start>> {
    let path = dir.join(STARTS_FILE);
    if !path.is_file() {
        return Ok(Vec::new());
    }
    let (starts, skipped) =
        gbac_ppo::read_json_lines(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    if skipped > 0 {
        eprintln!(
            "warning: {}: skipped {skipped} unreadable line(s)",
            path.display()
        );
    }
    Ok(starts)
}

/// Steps `from..to` of a run trained on one CPU.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// First step.
    pub from: u64,
    /// Step after the last.
    pub to: u64,
    /// The CPU.
    pub cpu: String,
    /// Its vector instructions.
    pub simd: String,
}

/// Which CPU trained which of the run's `steps`: each start trained from its step until the
/// next start, the last to `steps`. A resume goes on from its checkpoint, so what trained
/// after that step is gone: a start at an earlier step than the one before it cuts the
/// segments back. Neighbours on the same CPU are one segment. Steps before the first start
/// the file knows of (trained by a build older than the file) are left out.
pub fn segments(starts: &[Start], steps: u64) -> Vec<Segment> {
    const OPEN: u64 = u64::MAX;
    let mut out: Vec<Segment> = Vec::new();
    for s in starts {
        let at = s.global_step;
        out.retain(|seg| seg.from < at);
        match out.last_mut() {
            Some(last) if last.cpu == s.cpu && last.simd == s.simd => last.to = OPEN,
            last => {
                if let Some(last) = last {
                    last.to = last.to.min(at);
                }
                out.push(Segment {
                    from: at,
                    to: OPEN,
                    cpu: s.cpu.clone(),
                    simd: s.simd.clone(),
                });
            }
        }
    }
    if let Some(last) = out.last_mut() {
        last.to = steps.max(last.from);
    }
    out
}

#[cfg(feature = "runner")]
/// Segments in a line: `AVX2 (AMD EPYC, family 25 model 1) 0-3.0M; AVX-512 (...) 3.0M-15.0M`.
///
/// ```
/// use gbac::experiment::starts::{Start, describe, segments};
///
/// let mut first = Start::here(0);
/// (first.simd, first.cpu) = ("AVX2".into(), "EPYC".into());
/// let mut resumed = first.clone();
/// (resumed.global_step, resumed.simd) = (3_000_000, "AVX-512".into());
/// let trained = segments(&[first, resumed], 15_000_000);
/// assert_eq!(describe(&trained), "AVX2 (EPYC) 0-3.0M; AVX-512 (EPYC) 3.0M-15.0M");
/// ```
pub fn describe(segments: &[Segment]) -> String {
    segments
        .iter()
        .map(|s| {
            format!(
                "{} ({}) {}-{}",
                s.simd,
                s.cpu,
                super::report::format_steps(s.from as f64),
                super::report::format_steps(s.to as f64)
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn start(step: u64, simd: &str) -> Start {
        Start {
            global_step: step,
            unix_time: 0,
            cpu: "cpu".into(),
            simd: simd.into(),
            binary: "pong".into(),
            version: "0".into(),
        }
    }

    #[test]
    fn resumes_on_one_kind_are_one_segment_and_a_resume_from_earlier_cuts_back() {
        let spans = |starts: &[Start], steps| -> Vec<(u64, u64, String)> {
            segments(starts, steps)
                .into_iter()
                .map(|s| (s.from, s.to, s.simd))
                .collect()
        };
        let m = 1_000_000;
        assert_eq!(
            spans(
                &[
                    start(0, "AVX2"),
                    start(2 * m, "AVX2"),
                    start(5 * m, "AVX-512")
                ],
                15 * m
            ),
            [(0, 5 * m, "AVX2".into()), (5 * m, 15 * m, "AVX-512".into())]
        );
        // Resumed at 4M after the AVX-512 start at 5M (an older checkpoint put back): the
        // AVX-512 steps are gone, and AVX2 trained all that is left.
        assert_eq!(
            spans(
                &[
                    start(0, "AVX2"),
                    start(5 * m, "AVX-512"),
                    start(4 * m, "AVX2")
                ],
                15 * m
            ),
            [(0, 15 * m, "AVX2".into())]
        );
        // A start stopped before its first checkpoint, started again from the same step.
        assert_eq!(
            spans(&[start(0, "AVX-512"), start(0, "AVX2")], 10),
            [(0, 10, "AVX2".into())]
        );
        assert!(segments(&[], 10).is_empty());
    }
}
