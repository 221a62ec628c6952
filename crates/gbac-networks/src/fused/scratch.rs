//! Reused host buffers for the fused ops.
//!
//! A training minibatch gathers tens of megabytes of convolution patches and keeps
//! activations for the backward; fresh buffers of that size come from the kernel as new pages
//! that it zeroes on first touch, which measured as a quarter of a GBAC minibatch. Buffers
//! given back here are handed out again instead.

use std::sync::Mutex;

/// Buffers kept at most, and their total size at most (in `f32`s: 256 MiB).
const MAX_BUFFERS: usize = 16;
const MAX_FLOATS: usize = 64 << 20;

static POOL: Mutex<Vec<Vec<f32>>> = Mutex::new(Vec::new());

/// A buffer of `len` values whose contents are whatever it held before (for outputs that are
/// written in full: no zeroing pass).
pub(crate) fn reuse(len: usize) -> Vec<f32> {
    let mut v = pick(len);
    if v.len() >= len {
        v.truncate(len);
    } else {
        v.resize(len, 0.0);
    }
    v
}

/// An empty buffer with room for at least `len` values.
pub(crate) fn take(len: usize) -> Vec<f32> {
    let mut v = pick(len);
    v.clear();
    v
}

/// The smallest pooled buffer that fits, its old contents kept, or a new empty one.
fn pick(len: usize) -> Vec<f32> {
    let mut pool = POOL.lock().unwrap_or_else(|e| e.into_inner());
    // The smallest buffer that fits.
    let best = pool
        .iter()
        .enumerate()
        .filter(|(_, v)| v.capacity() >= len)
        .min_by_key(|(_, v)| v.capacity())
        .map(|(i, _)| i);
    match best {
        Some(i) => pool.swap_remove(i),
        None => Vec::with_capacity(len),
    }
}

/// A buffer of `len` zeros.
pub(crate) fn zeros(len: usize) -> Vec<f32> {
    let mut v = take(len);
    v.resize(len, 0.0);
    v
}

/// Gives a buffer back for reuse (small ones, and any larger than the whole pool, are
/// simply dropped).
pub(crate) fn give(v: Vec<f32>) {
    if v.capacity() < (1 << 16) || v.capacity() > MAX_FLOATS {
        return;
    }
    let mut pool = POOL.lock().unwrap_or_else(|e| e.into_inner());
    pool.push(v);
    // Over the limits: drop the smallest buffers first.
    while pool.len() > MAX_BUFFERS || pool.iter().map(Vec::capacity).sum::<usize>() > MAX_FLOATS {
        let smallest = pool
            .iter()
            .enumerate()
            .min_by_key(|(_, v)| v.capacity())
            .map(|(i, _)| i)
            .expect("the pool is not empty");
        pool.swap_remove(smallest);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_buffer_given_back_is_handed_out_again_cleared() {
        let mut v = take(1 << 17);
        v.resize(1 << 17, 3.0);
        let ptr = v.as_ptr();
        give(v);
        let w = zeros(1 << 17);
        // Another test may have taken it meanwhile; when it is ours, it is zeroed.
        if w.as_ptr() == ptr {
            assert!(w.iter().all(|&x| x == 0.0));
        }
        assert_eq!(w.len(), 1 << 17);
    }
}
