//! Retina configuration; frames are described by gbac-spaces' [`FrameShape`].

pub use gbac_spaces::FrameShape;
use serde::{Deserialize, Serialize};

/// How a glimpse is made: `num_patches` square patches centred on one location, patch `i`
/// of side `glimpse_size * scale^i`, each average-pooled back to `glimpse_size x glimpse_size`.
///
/// ```
/// use gbac_glimpse::RetinaConfig;
///
/// let config = RetinaConfig::new(40, 3);
/// assert_eq!(config.scale, 2);
/// assert_eq!(config.patch_side(2), Some(160));
/// assert_eq!(RetinaConfig::new(20, 2).with_scale(3).largest_side(), Some(60));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct RetinaConfig {
    /// Side `g` of every pooled patch, in pixels.
    pub glimpse_size: usize,
    /// Number of patches `P`.
    pub num_patches: usize,
    /// Ratio between the sides of consecutive patches (default 2, at least 2).
    pub scale: usize,
}

impl RetinaConfig {
    /// A retina of `num_patches` patches of `glimpse_size`, at the default scale 2.
    pub fn new(glimpse_size: usize, num_patches: usize) -> Self {
        Self {
            glimpse_size,
            num_patches,
            scale: 2,
        }
    }

    /// The same retina with another scale between consecutive patches.
    pub fn with_scale(mut self, scale: usize) -> Self {
        self.scale = scale;
        self
    }

    /// Pooling factor of patch `i`, `scale^i`; `None` on overflow.
    pub fn pool_factor(&self, patch: usize) -> Option<usize> {
        self.scale.checked_pow(u32::try_from(patch).ok()?)
    }

    /// Side of patch `i` in frame pixels, `glimpse_size * scale^i`; `None` on overflow.
    pub fn patch_side(&self, patch: usize) -> Option<usize> {
        self.glimpse_size.checked_mul(self.pool_factor(patch)?)
    }

    /// Side of the largest patch; `None` on overflow or without patches.
    pub fn largest_side(&self) -> Option<usize> {
        self.patch_side(self.num_patches.checked_sub(1)?)
    }

    /// Values in one glimpse of a frame with `channels` channels: `P * C * g^2`.
    ///
    /// This is also the number of pixels an agent processes per step (spec §2): 4,800 for
    /// 3 patches of 40 on a gray frame, against 33,600 for the whole 210x160 frame.
    ///
    /// ```
    /// assert_eq!(gbac_glimpse::RetinaConfig::new(40, 3).pixels_per_glimpse(1), 4_800);
    /// ```
    pub fn pixels_per_glimpse(&self, channels: usize) -> usize {
        self.num_patches * channels * self.glimpse_size * self.glimpse_size
    }
}
