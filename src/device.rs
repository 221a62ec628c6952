//! The device gbac's networks run on.
//!
//! burn 0.22 picks its backend at run time through a [`Device`]; gbac chooses its default in
//! this one place, [`default_device`], so that every example, test and benchmark runs on the
//! same backend and a different one is a change of one line (or one cargo feature).
//!
//! | cargo feature | backend | |
//! |---|---|---|
//! | `flex` (default) | burn-flex, CPU | gbac's default: 6-20x faster than burn-ndarray on gbac's shapes |
//! | `ndarray` | burn-ndarray, CPU | opt-in; deprecated upstream in burn 0.22 |

use std::fmt;

pub use burn::tensor::Device;

#[cfg(not(any(feature = "flex", feature = "ndarray")))]
compile_error!("gbac needs a CPU backend: enable the `flex` (default) or `ndarray` feature");

/// A CPU backend gbac can run its networks on.
///
/// ```
/// use gbac::device::CpuBackend;
///
/// assert_eq!(CpuBackend::default(), CpuBackend::Flex);
/// assert_eq!(CpuBackend::Flex.to_string(), "burn-flex");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum CpuBackend {
    /// burn-flex (burn's `flex` feature): the default.
    #[cfg(feature = "flex")]
    Flex,
    /// burn-ndarray (burn's `ndarray` feature): opt-in, deprecated upstream.
    #[cfg(feature = "ndarray")]
    NdArray,
}

impl CpuBackend {
    /// This backend's device, without autodiff (inference, rollouts).
    ///
    /// Call `.autodiff()` on it for training.
    pub fn device(self) -> Device {
        match self {
            #[cfg(feature = "flex")]
            Self::Flex => Device::flex(),
            #[cfg(feature = "ndarray")]
            #[allow(deprecated)]
            Self::NdArray => Device::ndarray(),
        }
    }
}

impl Default for CpuBackend {
    /// burn-flex when the `flex` feature is on (the default), else burn-ndarray.
    fn default() -> Self {
        #[cfg(feature = "flex")]
        return Self::Flex;
        #[cfg(not(feature = "flex"))]
        return Self::NdArray;
    }
}

impl fmt::Display for CpuBackend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            #[cfg(feature = "flex")]
            Self::Flex => "burn-flex",
            #[cfg(feature = "ndarray")]
            Self::NdArray => "burn-ndarray",
        })
    }
}

/// The device gbac computes on unless told otherwise: [`CpuBackend::default`]'s.
///
/// ```
/// use gbac::burn::tensor::Tensor;
///
/// let device = gbac::device::default_device();
/// let x = Tensor::<1>::from_floats([1.0, 2.0, 3.0], &device);
/// assert_eq!(x.sum().into_scalar::<f32>(), 6.0);
/// ```
pub fn default_device() -> Device {
    CpuBackend::default().device()
}
