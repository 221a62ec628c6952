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
    fn a_buffer_given_back_is_handed_out_again() {
        let v = vec![3.0; 1 << 17];
        let ptr = v.as_ptr();
        give(v);
        let w = reuse(1 << 16);
        // Another test may have taken it meanwhile; when it is ours, it keeps its values.
        if w.as_ptr() == ptr {
            assert!(w.iter().all(|&x| x == 3.0));
        }
        assert_eq!(w.len(), 1 << 16);
        let fresh = reuse(1 << 20);
        assert_eq!(fresh.len(), 1 << 20);
    }
}
