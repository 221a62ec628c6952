//! Fused CPU kernels with their own backward, taken at run time on burn-flex.
//!
//! burn-flex runs each tensor operation eagerly, and under autodiff every operation costs
//! some 20 us of bookkeeping whatever its size. GBAC's recurrences are thousands of tiny
//! operations per minibatch, so this module runs them as *one* autodiff operation each: the
//! forward loop works on host slices and keeps what its backward needs; the backward is the
//! reverse loop plus one GEMM (the `gemm` crate, which burn-flex's own matmul uses).
//!
//! The plain burn-op path stays: it is the reference the tests compare the fused ops against
//! (outputs and every gradient), and the path for every other backend. A fused op is taken
//! only when
//!
//! - the crate is built with its `flex` feature (the `gbac` facade's default),
//! - every input lives on burn-flex (with or without autodiff) as `f32`,
//! - and fused ops are [`enabled`] (the default; `GBAC_FUSED=0` in the environment or
//!   [`set_enabled(false)`](set_enabled) turns them off, e.g. to compare the two paths).
//!
//! ```
//! gbac_networks::fused::set_enabled(false);
//! assert!(!gbac_networks::fused::enabled());
//! gbac_networks::fused::set_enabled(true);
//! assert_eq!(gbac_networks::fused::enabled(), gbac_networks::fused::available());
//! ```

use std::sync::atomic::{AtomicU8, Ordering};

#[cfg(feature = "flex")]
pub(crate) mod conv;
#[cfg(feature = "flex")]
mod gemm;
#[cfg(feature = "flex")]
pub(crate) mod lstm;
#[cfg(feature = "flex")]
mod scratch;

const UNSET: u8 = 0;
const ON: u8 = 1;
const OFF: u8 = 2;

static STATE: AtomicU8 = AtomicU8::new(UNSET);

/// Whether this build carries the fused kernels (the crate's `flex` feature).
pub fn available() -> bool {
    cfg!(feature = "flex")
}

/// Whether fused ops are taken where they apply.
///
/// On by default when [`available`]; the environment variable `GBAC_FUSED=0` (read once, at
/// the first call) or [`set_enabled`] turns them off for the whole process.
pub fn enabled() -> bool {
    match STATE.load(Ordering::Relaxed) {
        ON => true,
        OFF => false,
        _ => {
            let on = available() && std::env::var("GBAC_FUSED").map_or(true, |v| v.trim() != "0");
            // Another thread may have set it meanwhile: keep its choice.
            let _ = STATE.compare_exchange(
                UNSET,
                if on { ON } else { OFF },
                Ordering::Relaxed,
                Ordering::Relaxed,
            );
            STATE.load(Ordering::Relaxed) == ON
        }
    }
}

/// Turns the fused ops on or off for the whole process (on has no effect unless
/// [`available`]).
pub fn set_enabled(on: bool) {
    STATE.store(if on && available() { ON } else { OFF }, Ordering::Relaxed);
}
