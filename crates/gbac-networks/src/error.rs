use thiserror::Error;

/// What can go wrong building or running a network; each message says how to fix it.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum NetworkError {
    /// A convolution's kernel is larger than its input.
    #[error(
        "the conv layers (kernel, stride) {layers} do not fit a {height}x{width} input: a kernel is larger than its input; use a larger input or smaller kernels"
    )]
    ConvDoesNotFit {
        /// Input height.
        height: usize,
        /// Input width.
        width: usize,
        /// The layers, as (kernel, stride) pairs.
        layers: String,
    },
    /// The retina cannot be built for this frame and glimpse.
    #[error("glimpse configuration: {0}")]
    Glimpse(#[from] gbac_glimpse::GlimpseError),
    /// A batch of frames has the wrong number of values.
    #[error(
        "expected {expected} frame values ({envs} envs x {frame} per frame of {shape}), got {got}; pass [N, C, H, W] frames of the model's frame shape"
    )]
    FrameLength {
        /// Values expected.
        expected: usize,
        /// Values received.
        got: usize,
        /// Envs in the batch.
        envs: usize,
        /// Values per frame.
        frame: usize,
        /// The frame shape, as `CxHxW`.
        shape: String,
    },
    /// A per-env or per-step input has the wrong length.
    #[error("`{what}` has {got} entries, expected {expected}")]
    Length {
        /// Which input.
        what: &'static str,
        /// Entries expected.
        expected: usize,
        /// Entries received.
        got: usize,
    },
    /// The actions given do not match the model's action space.
    #[error("actions: {0}")]
    Actions(String),
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    Config(String),
}
