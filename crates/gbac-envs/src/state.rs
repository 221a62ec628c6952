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
