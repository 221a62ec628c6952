//! Saved environment states: a wrapper's own state (JSON) followed by its inner
//! environment's bytes, each length-prefixed.

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::EnvError;

/// `own` then `inner`, or `None` when the inner environment cannot be saved.
pub(crate) fn nest<T: Serialize>(own: &T, inner: Option<Vec<u8>>) -> Option<Vec<u8>> {
    let inner = inner?;
    let own = serde_json::to_vec(own).ok()?;
    let mut out = Vec::with_capacity(8 + own.len() + inner.len());
    out.extend_from_slice(&(own.len() as u64).to_le_bytes());
    out.extend_from_slice(&own);
    out.extend_from_slice(&inner);
    Some(out)
}

/// Split bytes made by [`nest`] into the wrapper's state and the inner environment's.
pub(crate) fn unnest<'a, T: DeserializeOwned>(
    bytes: &'a [u8],
    what: &str,
) -> Result<(T, &'a [u8]), EnvError> {
    let bad = || EnvError::State(format!("not a saved {what} state"));
    let len = bytes.get(..8).ok_or_else(bad)?;
    let len = u64::from_le_bytes(len.try_into().expect("8 bytes")) as usize;
    let own = bytes.get(8..8 + len).ok_or_else(bad)?;
    let own = serde_json::from_slice(own).map_err(|e| EnvError::State(format!("{what}: {e}")))?;
    Ok((own, &bytes[8 + len..]))
}

/// `own` then, when there is one, `inner`: statistics, where the inner stack may keep none.
pub(crate) fn nest_maybe<T: Serialize>(own: &T, inner: Option<Vec<u8>>) -> Option<Vec<u8>> {
    let mut out = vec![u8::from(inner.is_some())];
    out.extend(nest(own, Some(inner.unwrap_or_default()))?);
    Some(out)
}

/// Split bytes made by [`nest_maybe`] into the wrapper's part and the inner stack's, if any.
pub(crate) fn unnest_maybe<'a, T: DeserializeOwned>(
    bytes: &'a [u8],
    what: &str,
) -> Result<(T, Option<&'a [u8]>), EnvError> {
    let bad = || EnvError::State(format!("not saved {what} statistics"));
    let (&flag, rest) = bytes.split_first().ok_or_else(bad)?;
    let (own, inner) = unnest(rest, what)?;
    match (flag, inner.is_empty()) {
        (0, true) => Ok((own, None)),
        (1, _) => Ok((own, Some(inner))),
        _ => Err(bad()),
    }
}

/// Loads `saved` (an inner stack's part of some statistics) into `env`; with none saved,
/// refuses an `env` that keeps statistics (built otherwise than the saved one), naming `what`.
pub(crate) fn load_statistics_into<E: crate::Env + ?Sized>(
    env: &mut E,
    saved: Option<&[u8]>,
    what: &str,
) -> Result<(), EnvError> {
    match saved {
        Some(saved) => env.load_statistics(saved),
        None if env.save_statistics().is_some() => Err(EnvError::State(format!(
            "the saved statistics hold none for {what}, which keeps some: it was built \
             differently"
        ))),
        None => Ok(()),
    }
}

/// A leaf environment's state.
pub(crate) fn encode<T: Serialize>(state: &T) -> Option<Vec<u8>> {
    serde_json::to_vec(state).ok()
}

/// Read a leaf environment's state.
pub(crate) fn decode<T: DeserializeOwned>(bytes: &[u8], what: &str) -> Result<T, EnvError> {
    serde_json::from_slice(bytes)
        .map_err(|e| EnvError::State(format!("not a saved {what} state: {e}")))
}

/// The first bytes of a batch's binary state (older checkpoints hold JSON, which starts with
/// `[`).
const BATCH_MAGIC: &[u8; 4] = b"GBVS";
const BATCH_STATES: u8 = 1;
const BATCH_STATISTICS: u8 = 2;

fn put(out: &mut Vec<u8>, bytes: &[u8]) {
    out.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
    out.extend_from_slice(bytes);
}

/// Reads a batch's binary state, naming `what` in errors.
struct Reader<'a> {
    bytes: &'a [u8],
    what: &'a str,
}

impl<'a> Reader<'a> {
    fn bad(&self) -> EnvError {
        EnvError::State(format!("not a saved {} (cut short or damaged)", self.what))
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], EnvError> {
        if self.bytes.len() < n {
            return Err(self.bad());
        }
        let (head, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Ok(head)
    }

    fn u64(&mut self) -> Result<u64, EnvError> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }

    fn part(&mut self) -> Result<Vec<u8>, EnvError> {
        let len = usize::try_from(self.u64()?).map_err(|_| self.bad())?;
        Ok(self.take(len)?.to_vec())
    }

    /// The header: the magic, `kind` and the entry count.
    fn open(bytes: &'a [u8], kind: u8, what: &'a str) -> Result<(Self, usize), EnvError> {
        let mut r = Self { bytes, what };
        if r.take(4)? != BATCH_MAGIC || r.take(1)?[0] != kind {
            return Err(r.bad());
        }
        let n = usize::try_from(r.u64()?).map_err(|_| r.bad())?;
        Ok((r, n))
    }

    fn done(&self) -> Result<(), EnvError> {
        if self.bytes.is_empty() {
            Ok(())
        } else {
            Err(self.bad())
        }
    }
}

/// A batch's state: each env's bytes and the batch's current frames, length-prefixed
/// binary (a frame byte is one byte, not a JSON number).
pub(crate) fn encode_batch(states: &[Vec<u8>], observations: &[u8]) -> Vec<u8> {
    let total = states.iter().map(|s| s.len() + 8).sum::<usize>() + observations.len() + 21;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(BATCH_MAGIC);
    out.push(BATCH_STATES);
    out.extend_from_slice(&(states.len() as u64).to_le_bytes());
    for s in states {
        put(&mut out, s);
    }
    put(&mut out, observations);
    out
}

/// Reads [`encode_batch`]'s bytes, or the JSON older gbac wrote.
pub(crate) fn decode_batch(bytes: &[u8], what: &str) -> Result<(Vec<Vec<u8>>, Vec<u8>), EnvError> {
    if !bytes.starts_with(BATCH_MAGIC) {
        return decode(bytes, what);
    }
    let (mut r, n) = Reader::open(bytes, BATCH_STATES, what)?;
    let states = (0..n).map(|_| r.part()).collect::<Result<Vec<_>, _>>()?;
    let observations = r.part()?;
    r.done()?;
    Ok((states, observations))
}

/// A batch's statistics, one optional entry per env, length-prefixed binary.
pub(crate) fn encode_statistics(all: &[Option<Vec<u8>>]) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(BATCH_MAGIC);
    out.push(BATCH_STATISTICS);
    out.extend_from_slice(&(all.len() as u64).to_le_bytes());
    for s in all {
        match s {
            Some(s) => {
                out.push(1);
                put(&mut out, s);
            }
            None => out.push(0),
        }
    }
    out
}

/// Reads [`encode_statistics`]'s bytes, or the JSON older gbac wrote.
pub(crate) fn decode_statistics(
    bytes: &[u8],
    what: &str,
) -> Result<Vec<Option<Vec<u8>>>, EnvError> {
    if !bytes.starts_with(BATCH_MAGIC) {
        return decode(bytes, what);
    }
    let (mut r, n) = Reader::open(bytes, BATCH_STATISTICS, what)?;
    let mut all = Vec::with_capacity(n.min(1 << 16));
    for _ in 0..n {
        all.push(match r.take(1)?[0] {
            0 => None,
            1 => Some(r.part()?),
            _ => return Err(r.bad()),
        });
    }
    r.done()?;
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_round_trip_in_binary_and_old_json_still_reads() {
        let states = vec![vec![1, 2, 3], vec![], vec![255; 1000]];
        let frames: Vec<u8> = (0..=255).collect();
        let bytes = encode_batch(&states, &frames);
        assert!(bytes.len() < 1000 + 256 + 64, "one byte per byte");
        assert_eq!(
            decode_batch(&bytes, "b").unwrap(),
            (states.clone(), frames.clone())
        );
        let old = serde_json::to_vec(&(&states, &frames)).unwrap();
        assert_eq!(decode_batch(&old, "b").unwrap(), (states, frames));

        let all = vec![Some(vec![7, 8]), None, Some(vec![])];
        let bytes = encode_statistics(&all);
        assert_eq!(decode_statistics(&bytes, "s").unwrap(), all);
        let old = serde_json::to_vec(&all).unwrap();
        assert_eq!(decode_statistics(&old, "s").unwrap(), all);
    }

    #[test]
    fn a_cut_or_damaged_batch_is_an_error_that_names_it() {
        let bytes = encode_batch(&[vec![1, 2, 3]], &[9; 10]);
        for cut in [3, 5, 13, 20, bytes.len() - 1] {
            let err = decode_batch(&bytes[..cut], "ThreadedVecEnv").unwrap_err();
            assert!(
                err.to_string().contains("not a saved ThreadedVecEnv"),
                "{cut}: {err}"
            );
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(decode_batch(&longer, "b").is_err());
        let stats = encode_statistics(&[Some(vec![1])]);
        assert!(
            decode_batch(&stats, "b").is_err(),
            "statistics are not a state"
        );
        let mut bad = stats.clone();
        bad[13] = 7;
        assert!(decode_statistics(&bad, "s").is_err());
    }
}
