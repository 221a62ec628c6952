//! The crate's error type.

use crate::config::FrameShape;

/// What can go wrong when configuring a retina or extracting glimpses.
///
/// Every message says what was wrong and how to fix it.
///
/// ```
/// use gbac_glimpse::{FrameShape, GlimpseError, Retina, RetinaConfig};
///
/// let err = Retina::new(&RetinaConfig::new(80, 3), FrameShape::new(1, 210, 160)).unwrap_err();
/// assert!(matches!(err, GlimpseError::DoesNotFit { max_glimpse_size: 40, .. }));
/// assert_eq!(
///     err.to_string(),
///     "3 patches of 80 need 320 pixels, the frame is 210x160; at most 40 fits with 3 patches"
/// );
/// ```
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GlimpseError {
    /// A size in the configuration or the frame shape is zero.
    #[error("{what} is 0; it must be at least 1")]
    ZeroSize {
        /// Which size was zero (e.g. `glimpse_size`, `frame height`).
        what: &'static str,
    },

    /// The scale between consecutive patches is below 2.
    #[error(
        "scale is {scale}; it must be at least 2 (each patch is `scale` times the side of the one before)"
    )]
    ScaleTooSmall {
        /// The scale that was asked for.
        scale: usize,
    },

    /// The largest patch does not fit the frame.
    #[error("{}", does_not_fit_message(*.num_patches, *.glimpse_size, *.largest_side, *.height, *.width, *.max_glimpse_size, *.max_patches))]
    DoesNotFit {
        /// Number of patches asked for.
        num_patches: usize,
        /// Glimpse size asked for.
        glimpse_size: usize,
        /// Side of the largest patch, `glimpse_size * scale^(num_patches - 1)`
        /// (saturated at `usize::MAX`).
        largest_side: usize,
        /// Frame height.
        height: usize,
        /// Frame width.
        width: usize,
        /// The largest glimpse size that fits with `num_patches` patches (0 if none does).
        max_glimpse_size: usize,
        /// The largest number of patches that fits with a glimpse size of 1.
        max_patches: usize,
    },

    /// The frame buffer does not hold `locations.len()` frames of the retina's shape.
    #[error(
        "the frame buffer holds {got} values, but {batch} location(s) need {batch} frame(s) of {shape} = {expected} values (layout [batch, channels, height, width])"
    )]
    FrameBufferLength {
        /// Length of the buffer passed in.
        got: usize,
        /// Length that `batch` frames need.
        expected: usize,
        /// Number of locations, i.e. of frames expected.
        batch: usize,
        /// Shape of one frame.
        shape: FrameShape,
    },

    /// The output buffer does not have room for exactly `batch` glimpses.
    #[error(
        "the output buffer holds {got} values, but {batch} glimpse(s) of {glimpse_len} values need {expected}; size it with `Retina::output_len({batch})`"
    )]
    OutputBufferLength {
        /// Length of the buffer passed in.
        got: usize,
        /// Length that `batch` glimpses need.
        expected: usize,
        /// Number of locations.
        batch: usize,
        /// Values in one glimpse.
        glimpse_len: usize,
    },

    /// A location has a NaN coordinate.
    #[error(
        "location {index} is [{}, {}]: a NaN coordinate has no place in the frame; check the policy that produced it",
        .location[0], .location[1]
    )]
    NanLocation {
        /// Index of the location in the batch.
        index: usize,
        /// The location as given.
        location: [f32; 2],
    },
}

fn does_not_fit_message(
    num_patches: usize,
    glimpse_size: usize,
    largest_side: usize,
    height: usize,
    width: usize,
    max_glimpse_size: usize,
    max_patches: usize,
) -> String {
    let need = if largest_side == usize::MAX {
        "more pixels than a usize counts".to_string()
    } else {
        format!("{largest_side} pixels")
    };
    let fix = if max_glimpse_size > 0 {
        format!("at most {max_glimpse_size} fits with {num_patches} patches")
    } else {
        format!(
            "no glimpse size fits with {num_patches} patches; use at most {max_patches} patch(es)"
        )
    };
    format!(
        "{num_patches} patches of {glimpse_size} need {need}, the frame is {height}x{width}; {fix}"
    )
}
