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

use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};

#[cfg(feature = "flex")]
mod adam;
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
static CALLS: AtomicU64 = AtomicU64::new(0);

/// How many fused operations have run in this process (a diagnostic: tests and benches use
/// it to check that the fast path is taken where it should be).
pub fn calls() -> u64 {
    CALLS.load(Ordering::Relaxed)
}

#[cfg(feature = "flex")]
fn count() {
    CALLS.fetch_add(1, Ordering::Relaxed);
}

/// The inputs of one fused op as burn-flex primitives: all on autodiff (those that were plain
/// burn-flex tensors lifted in as untracked leaves, as burn's own ops do when a rollout's
/// stored state meets a model being trained), or all plain; `None` when any input lives on
/// another backend.
#[cfg(feature = "flex")]
pub(crate) enum Inputs<const N: usize> {
    Autodiff([AdTensor; N]),
    Plain([burn_flex::FlexTensor; N]),
}

/// A flex tensor that owns `values` (no copy) in `shape`.
#[cfg(feature = "flex")]
pub(crate) fn flex_tensor<const D: usize>(
    values: Vec<f32>,
    shape: [usize; D],
) -> burn_flex::FlexTensor {
    burn_flex::FlexTensor::from_data(burn::tensor::TensorData::new(values, shape))
}

/// A contiguous `f32` flex tensor (a copy only when it is strided), or `None` for any other
/// dtype.
#[cfg(feature = "flex")]
pub(crate) fn contiguous(t: &burn_flex::FlexTensor) -> Option<burn_flex::FlexTensor> {
    if t.dtype() != burn::tensor::DType::F32 {
        return None;
    }
    Some(if t.as_slice::<f32>().is_some() {
        t.clone()
    } else {
        t.to_contiguous()
    })
}

/// The values of a tensor [`contiguous`] returned.
#[cfg(feature = "flex")]
pub(crate) fn slice(t: &burn_flex::FlexTensor) -> &[f32] {
    t.as_slice::<f32>()
        .expect("fused op: a contiguous f32 tensor")
}

/// burn-flex's autodiff tensor primitive.
#[cfg(feature = "flex")]
type AdTensor = <burn::backend::Autodiff<burn::backend::Flex> as burn::backend::BackendTypes>::FloatTensorPrimitive;

/// One input of a fused op: an autodiff or a plain burn-flex primitive.
#[cfg(feature = "flex")]
pub(crate) enum One {
    Ad(AdTensor),
    Plain(burn_flex::FlexTensor),
}

/// `t` as a burn-flex primitive, or `None` when it lives on another backend.
#[cfg(feature = "flex")]
pub(crate) fn one<const D: usize>(t: &burn::tensor::Tensor<D>) -> Option<One> {
    use burn::backend::{Autodiff, Flex};
    match t.clone().try_into_primitive::<Autodiff<Flex>>() {
        Ok(ad) => Some(One::Ad(ad)),
        Err(_) => t.clone().try_into_primitive::<Flex>().ok().map(One::Plain),
    }
}

/// See [`Inputs`]; counts the op as run.
#[cfg(feature = "flex")]
pub(crate) fn inputs<const N: usize>(all: [Option<One>; N]) -> Option<Inputs<N>> {
    if all.iter().any(Option::is_none) {
        return None;
    }
    let all = all.map(|o| o.expect("checked above"));
    count();
    if all.iter().any(|o| matches!(o, One::Ad(_))) {
        Some(Inputs::Autodiff(all.map(|one| match one {
            One::Ad(ad) => ad,
            One::Plain(p) => AdTensor::new(p),
        })))
    } else {
        Some(Inputs::Plain(all.map(|one| match one {
            One::Plain(p) => p,
            One::Ad(_) => unreachable!("no autodiff input"),
        })))
    }
}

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

/// Adam with burn's default betas and `epsilon` for a [`burn::optim::ModuleOptimizer`]: on
/// burn-flex each parameter's step is one pass over its values (`FusedAdam`), giving burn's
/// [`Adam`](burn::optim::Adam) bits at a fraction of its time; elsewhere, and with fused ops
/// disabled, it is burn's Adam. Its state is burn's `AdamState`, so either one loads the
/// other's saved state.
///
/// ```
/// let optimizer = gbac_networks::fused::adam(1e-5);
/// # let _ = optimizer;
/// ```
pub fn adam(epsilon: f32) -> burn::optim::ModuleOptimizer {
    #[cfg(feature = "flex")]
    {
        burn::optim::ModuleOptimizer::from(adam::FusedAdam::new(epsilon))
    }
    #[cfg(not(feature = "flex"))]
    {
        burn::optim::AdamConfig::new().with_epsilon(epsilon).init()
    }
}

thread_local! {
    static ONE_THREAD: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with this thread's fused ops kept on this thread: a large convolution then runs
/// its two halves one after the other instead of handing one to a second thread.
///
/// For callers that already keep every core busy, such as the PPO update running the
/// halves of a minibatch on threads of their own. The numbers are the same either way (the
/// halves are fixed by the batch); only where they run changes.
///
/// ```
/// use gbac_networks::fused;
///
/// assert!(!fused::on_one_thread());
/// let inside = fused::one_thread(fused::on_one_thread);
/// assert!(inside && !fused::on_one_thread());
/// ```
pub fn one_thread<R>(f: impl FnOnce() -> R) -> R {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            ONE_THREAD.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(ONE_THREAD.with(|c| c.replace(true)));
    f()
}

/// Whether this thread is inside [`one_thread`].
pub fn on_one_thread() -> bool {
    ONE_THREAD.with(std::cell::Cell::get)
}
