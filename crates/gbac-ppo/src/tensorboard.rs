//! TensorBoard event files: the scalars of `metrics.jsonl`, under the same names, with the
//! environment step as the x axis, so that a gbac run sits beside a CleanRL or
//! Stable-Baselines3 run in one dashboard (`tensorboard --logdir runs`).
//!
//! An event file is a sequence of TFRecords, each an `Event` protocol buffer: the first says
//! the file's version, each one after holds one update's scalars. A record is its length
//! (`u64`, little-endian), the masked CRC-32C of those 8 bytes, the data, and the masked
//! CRC-32C of the data. Only the few protobuf fields a scalar needs are written, by hand:
//!
//! | message | field | number, wire type |
//! |---|---|---|
//! | `Event` | `wall_time` (double) | 1, fixed64 |
//! | `Event` | `step` (int64) | 2, varint |
//! | `Event` | `file_version` (string) | 3, length-delimited |
//! | `Event` | `summary` (`Summary`) | 5, length-delimited |
//! | `Summary` | `value` (repeated `Value`) | 1, length-delimited |
//! | `Summary.Value` | `tag` (string) | 1, length-delimited |
//! | `Summary.Value` | `simple_value` (float) | 2, fixed32 |
//!
//! A trainer with a run directory keeps one such file there (see
//! [`Trainer::with_tensorboard`](crate::Trainer::with_tensorboard)): on each start or resume
//! it is written anew from `metrics.jsonl` (already cut back to the checkpoint, so no step
//! appears twice) and then appended to, one event per update, flushed as it comes.
//! [`write_run_events`] does the same for any run directory, e.g. one trained without them.
//!
//! ```
//! use gbac_ppo::tensorboard::{EventWriter, read_scalars};
//!
//! # let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("events.out.tfevents.1.gbac");
//! let mut writer = EventWriter::create(&path, 1.0e9).unwrap();
//! writer.write_scalars(256, 1.0e9 + 1.5, &[("charts/SPS".into(), 1200.0)]).unwrap();
//! drop(writer);
//! let scalars = read_scalars(&path).unwrap();
//! assert_eq!(scalars.len(), 1);
//! assert_eq!((scalars[0].step, scalars[0].tag.as_str(), scalars[0].value), (256, "charts/SPS", 1200.0));
//! ```

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::PpoError;
use crate::metrics::{Metrics, read_json_lines};

/// The version string of the event format TensorBoard reads (`Event.file_version`).
pub const FILE_VERSION: &str = "brain.Event:2";

/// The suffix of the event files gbac writes (TensorBoard finds any file whose name holds
/// `tfevents`; the suffix tells gbac's own apart, so a rewrite removes only those).
pub const FILE_SUFFIX: &str = ".gbac";

/// Seconds since the Unix epoch, now.
pub fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The CRC-32C of `data`, masked as TFRecords store it (rotated right by 15 bits, plus a
/// constant), so that a CRC of data holding CRCs stays well distributed.
///
/// ```
/// // The Castagnoli check value of "123456789" is 0xE3069283.
/// let crc: u32 = 0xE306_9283;
/// let masked = crc.rotate_right(15).wrapping_add(0xA282_EAD8);
/// assert_eq!(gbac_ppo::tensorboard::masked_crc32c(b"123456789"), masked);
/// ```
pub fn masked_crc32c(data: &[u8]) -> u32 {
    crc32c::crc32c(data)
        .rotate_right(15)
        .wrapping_add(0xA282_EAD8)
}

/// `data` framed as one TFRecord.
pub fn record(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut out = Vec::with_capacity(data.len() + 16);
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    out
}

fn varint(mut v: u64, out: &mut Vec<u8>) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn key(field: u32, wire: u8, out: &mut Vec<u8>) {
    varint(u64::from(field << 3 | u32::from(wire)), out);
}

fn bytes_field(field: u32, bytes: &[u8], out: &mut Vec<u8>) {
    key(field, 2, out);
    varint(bytes.len() as u64, out);
    out.extend_from_slice(bytes);
}

/// An `Event` with `wall_time` and `step` and either a `file_version` or a summary of
/// `scalars` (`simple_value`s), encoded.
fn event(
    wall_time: f64,
    step: i64,
    file_version: Option<&str>,
    scalars: &[(String, f64)],
) -> Vec<u8> {
    let mut out = Vec::with_capacity(16 + scalars.len() * 40);
    key(1, 1, &mut out);
    out.extend_from_slice(&wall_time.to_le_bytes());
    if step != 0 {
        key(2, 0, &mut out);
        // int64 is encoded as its two's-complement u64.
        varint(step as u64, &mut out);
    }
    if let Some(version) = file_version {
        bytes_field(3, version.as_bytes(), &mut out);
    }
    if !scalars.is_empty() {
        let mut summary = Vec::with_capacity(scalars.len() * 40);
        let mut value = Vec::with_capacity(64);
        for (tag, v) in scalars {
            value.clear();
            bytes_field(1, tag.as_bytes(), &mut value);
            key(2, 5, &mut value);
            value.extend_from_slice(&(*v as f32).to_le_bytes());
            bytes_field(1, &value, &mut summary);
        }
        bytes_field(5, &summary, &mut out);
    }
    out
}

/// One scalar read back from an event file.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalarEvent {
    /// The x axis: environment steps.
    pub step: i64,
    /// Seconds since the Unix epoch when it was written.
    pub wall_time: f64,
    /// Its name, e.g. `charts/episodic_return`.
    pub tag: String,
    /// Its value (event files hold `f32`).
    pub value: f32,
}

/// Appends events to a TensorBoard event file, each flushed as it is written, so that a
/// crash loses at most the record it was writing (which readers skip).
#[derive(Debug)]
pub struct EventWriter {
    out: BufWriter<File>,
    path: PathBuf,
}

impl EventWriter {
    /// Creates (or truncates) the event file `path` and writes its version event, dated
    /// `wall_time` (seconds since the Unix epoch, e.g. [`unix_now`]).
    ///
    /// # Errors
    /// I/O errors, with the path.
    pub fn create(path: &Path, wall_time: f64) -> Result<Self, PpoError> {
        let file = File::create(path).map_err(PpoError::io(path))?;
        let mut writer = Self {
            out: BufWriter::new(file),
            path: path.to_path_buf(),
        };
        writer.write_event(&event(wall_time, 0, Some(FILE_VERSION), &[]))?;
        Ok(writer)
    }

    /// Opens an existing event file to append to it.
    ///
    /// # Errors
    /// I/O errors, with the path.
    pub fn append(path: &Path) -> Result<Self, PpoError> {
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(PpoError::io(path))?;
        Ok(Self {
            out: BufWriter::new(file),
            path: path.to_path_buf(),
        })
    }

    /// The file it writes.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes one event holding `scalars` at `step`, dated `wall_time`. Values are stored as
    /// `f32`; non-finite ones are written as they are (TensorBoard shows them as NaN or inf).
    ///
    /// # Errors
    /// I/O errors, with the path.
    pub fn write_scalars(
        &mut self,
        step: u64,
        wall_time: f64,
        scalars: &[(String, f64)],
    ) -> Result<(), PpoError> {
        let step = i64::try_from(step).map_err(|_| {
            PpoError::io(&self.path)(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("step {step} does not fit TensorBoard's int64"),
            ))
        })?;
        self.write_event(&event(wall_time, step, None, scalars))
    }

    /// Writes one update's [`Metrics`] (its [`scalars`](Metrics::scalars) at its
    /// `global_step`, dated by its `wall_time`, else now).
    ///
    /// # Errors
    /// I/O errors, with the path.
    pub fn write_metrics(&mut self, metrics: &Metrics) -> Result<(), PpoError> {
        self.write_scalars(
            metrics.global_step,
            metrics.wall_time.unwrap_or_else(unix_now),
            &metrics.scalars(),
        )
    }

    fn write_event(&mut self, data: &[u8]) -> Result<(), PpoError> {
        self.out
            .write_all(&record(data))
            .and_then(|()| self.out.flush())
            .map_err(PpoError::io(&self.path))
    }
}

/// A protobuf reader over one message's bytes: just what [`read_scalars`] needs.
struct Fields<'a> {
    data: &'a [u8],
}

enum Field<'a> {
    Varint(u64),
    Fixed64([u8; 8]),
    Bytes(&'a [u8]),
    Fixed32([u8; 4]),
}

impl<'a> Fields<'a> {
    fn varint(&mut self) -> Option<u64> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let (&b, rest) = self.data.split_first()?;
            self.data = rest;
            v |= u64::from(b & 0x7F) << shift;
            if b < 0x80 {
                return Some(v);
            }
        }
        None
    }

    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        (self.data.len() >= n).then(|| {
            let (head, rest) = self.data.split_at(n);
            self.data = rest;
            head
        })
    }

    /// The next `(field number, value)`, `None` at the end, `Some(Err)` on bad bytes.
    fn next_field(&mut self) -> Option<Result<(u64, Field<'a>), ()>> {
        if self.data.is_empty() {
            return None;
        }
        let parsed = (|| {
            let k = self.varint()?;
            let field = match k & 7 {
                0 => Field::Varint(self.varint()?),
                1 => Field::Fixed64(self.take(8)?.try_into().ok()?),
                2 => {
                    let n = usize::try_from(self.varint()?).ok()?;
                    Field::Bytes(self.take(n)?)
                }
                5 => Field::Fixed32(self.take(4)?.try_into().ok()?),
                _ => return None,
            };
            Some((k >> 3, field))
        })();
        Some(parsed.ok_or(()))
    }
}

/// Decodes one `Event` into its scalars (none for the version event).
fn decode_event(data: &[u8]) -> Result<Vec<ScalarEvent>, ()> {
    let (mut wall_time, mut step) = (0.0, 0i64);
    let mut values = Vec::new();
    let mut fields = Fields { data };
    while let Some(f) = fields.next_field() {
        match f? {
            (1, Field::Fixed64(b)) => wall_time = f64::from_le_bytes(b),
            (2, Field::Varint(v)) => step = v as i64,
            (5, Field::Bytes(summary)) => {
                let mut summary = Fields { data: summary };
                while let Some(v) = summary.next_field() {
                    if let (1, Field::Bytes(value)) = v? {
                        let (mut tag, mut simple) = (String::new(), None);
                        let mut value = Fields { data: value };
                        while let Some(v) = value.next_field() {
                            match v? {
                                (1, Field::Bytes(t)) => {
                                    tag = String::from_utf8(t.to_vec()).map_err(|_| ())?;
                                }
                                (2, Field::Fixed32(b)) => simple = Some(f32::from_le_bytes(b)),
                                _ => {}
                            }
                        }
                        if let Some(value) = simple {
                            values.push((tag, value));
                        }
                    }
                }
            }
            _ => {}
        }
    }
    Ok(values
        .into_iter()
        .map(|(tag, value)| ScalarEvent {
            step,
            wall_time,
            tag,
            value,
        })
        .collect())
}

/// Reads the `simple_value` scalars of an event file, in file order. A record cut short at
/// the end (a crash while writing it) is skipped, as TensorBoard does.
///
/// # Errors
/// The file cannot be read; a record whose CRC does not match or whose event does not
/// decode (the byte offset is named).
pub fn read_scalars(path: &Path) -> Result<Vec<ScalarEvent>, PpoError> {
    let bytes = std::fs::read(path).map_err(PpoError::io(path))?;
    let bad = |offset: usize, what: &str| {
        PpoError::io(path)(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("event file record at byte {offset}: {what}"),
        ))
    };
    let mut out = Vec::new();
    let mut at = 0;
    while bytes.len() - at >= 12 {
        let len_bytes = &bytes[at..at + 8];
        let crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().expect("4 bytes"));
        if masked_crc32c(len_bytes) != crc {
            return Err(bad(at, "length CRC mismatch"));
        }
        let len = u64::from_le_bytes(len_bytes.try_into().expect("8 bytes"));
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|n| (at + 12).checked_add(n))
            .filter(|&end| end + 4 <= bytes.len())
        else {
            break; // cut short
        };
        let data = &bytes[at + 12..end];
        let crc = u32::from_le_bytes(bytes[end..end + 4].try_into().expect("4 bytes"));
        if masked_crc32c(data) != crc {
            return Err(bad(at, "data CRC mismatch"));
        }
        out.extend(decode_event(data).map_err(|()| bad(at, "not a readable Event"))?);
        at = end + 4;
    }
    Ok(out)
}

/// gbac's event files in `dir`, by name.
pub fn event_files(dir: &Path) -> Result<Vec<PathBuf>, PpoError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(PpoError::io(dir)(e)),
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("events.out.tfevents.") && n.ends_with(FILE_SUFFIX))
        })
        .collect();
    files.sort();
    Ok(files)
}

/// Writes the TensorBoard event file of the run directory `dir` anew from its
/// `metrics.jsonl` (one event per update line, at its `global_step`) and returns an
/// [`EventWriter`] appending to it. The new file is named after the time
/// (`events.out.tfevents.<unix seconds>.gbac`, so TensorBoard, which follows a directory's
/// newest file, moves to it) and written under a temporary name first; gbac's older event
/// files in `dir` are removed once it is in place. A missing `metrics.jsonl` gives a file
/// with the version event alone.
///
/// # Errors
/// I/O errors, with the path.
pub fn write_run_events(dir: &Path) -> Result<EventWriter, PpoError> {
    let metrics_path = dir.join("metrics.jsonl");
    let metrics: Vec<Metrics> = if metrics_path.is_file() {
        read_json_lines(&metrics_path)?.0
    } else {
        Vec::new()
    };
    let now = unix_now();
    let old = event_files(dir)?;
    // A later name than any file already there, even within the same second.
    let mut secs = now as u64;
    let name = |secs: u64| dir.join(format!("events.out.tfevents.{secs:010}{FILE_SUFFIX}"));
    while old.iter().any(|p| *p > name(secs)) {
        secs += 1;
    }
    let path = name(secs);
    let tmp = dir.join(".events.tmp");
    {
        let first = metrics.first().and_then(|m| m.wall_time).unwrap_or(now);
        let mut writer = EventWriter::create(&tmp, first)?;
        for m in &metrics {
            writer.write_metrics(m)?;
        }
    }
    std::fs::rename(&tmp, &path).map_err(PpoError::io(&path))?;
    for stale in old.into_iter().filter(|p| *p != path) {
        std::fs::remove_file(&stale).map_err(PpoError::io(&stale))?;
    }
    EventWriter::append(&path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_by_hand() {
        let enc = |v| {
            let mut out = Vec::new();
            varint(v, &mut out);
            out
        };
        assert_eq!(enc(0), [0]);
        assert_eq!(enc(1), [1]);
        assert_eq!(enc(127), [0x7F]);
        assert_eq!(enc(300), [0xAC, 0x02]);
        assert_eq!(enc(u64::MAX).len(), 10);
    }

    #[test]
    fn scalar_event_bytes_by_hand() {
        // wall_time 0.5, step 300, one value "a" = 1.0.
        let bytes = event(0.5, 300, None, &[("a".into(), 1.0)]);
        let mut want = vec![0x09];
        want.extend_from_slice(&0.5f64.to_le_bytes());
        want.extend_from_slice(&[0x10, 0xAC, 0x02]);
        // summary (5, LEN 10) { value (1, LEN 8) { tag (1, LEN 1) "a", simple_value (2, I32) 1.0 } }
        want.extend_from_slice(&[0x2A, 10, 0x0A, 8, 0x0A, 1, b'a', 0x15]);
        want.extend_from_slice(&1.0f32.to_le_bytes());
        assert_eq!(bytes, want);
        let back = decode_event(&bytes).unwrap();
        assert_eq!(
            back,
            [ScalarEvent {
                step: 300,
                wall_time: 0.5,
                tag: "a".into(),
                value: 1.0
            }]
        );
    }

    #[test]
    fn version_event_bytes_by_hand() {
        let bytes = event(2.0, 0, Some(FILE_VERSION), &[]);
        let mut want = vec![0x09];
        want.extend_from_slice(&2.0f64.to_le_bytes());
        want.extend_from_slice(&[0x1A, 13]);
        want.extend_from_slice(b"brain.Event:2");
        assert_eq!(bytes, want);
        assert!(decode_event(&bytes).unwrap().is_empty());
    }

    #[test]
    fn record_framing() {
        let r = record(b"xyz");
        assert_eq!(r.len(), 8 + 4 + 3 + 4);
        assert_eq!(&r[..8], &3u64.to_le_bytes());
        assert_eq!(&r[8..12], &masked_crc32c(&3u64.to_le_bytes()).to_le_bytes());
        assert_eq!(&r[12..15], b"xyz");
        assert_eq!(&r[15..], &masked_crc32c(b"xyz").to_le_bytes());
    }

    #[test]
    fn a_cut_record_is_skipped_and_a_corrupt_one_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("events.out.tfevents.1.gbac");
        let mut w = EventWriter::create(&path, 1.0).unwrap();
        w.write_scalars(8, 2.0, &[("x".into(), 3.0)]).unwrap();
        w.write_scalars(16, 3.0, &[("x".into(), 4.0)]).unwrap();
        drop(w);
        let full = std::fs::read(&path).unwrap();
        std::fs::write(&path, &full[..full.len() - 3]).unwrap();
        let back = read_scalars(&path).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!((back[0].step, back[0].value), (8, 3.0));
        let mut corrupt = full.clone();
        let last = corrupt.len() - 6;
        corrupt[last] ^= 0xFF;
        std::fs::write(&path, corrupt).unwrap();
        let err = read_scalars(&path).unwrap_err().to_string();
        assert!(err.contains("CRC mismatch"), "{err}");
    }
}
