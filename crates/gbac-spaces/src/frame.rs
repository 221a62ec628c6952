//! The shape of a frame.

use std::fmt;

use serde::{Deserialize, Serialize};

/// Shape `[channels, height, width]` of one `u8` frame, stored channel-major, row-major:
/// an environment's observation, the retina's input, a network's frame.
///
/// ```
/// use gbac_spaces::FrameShape;
///
/// let atari = FrameShape::new(1, 210, 160);
/// assert_eq!(atari.len(), 33_600);
/// assert_eq!(atari.plane_len(), 33_600);
/// assert_eq!(atari.to_string(), "1x210x160");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct FrameShape {
    /// Channels `C` (1 for gray frames, 3 for RGB, `k` for `k` stacked gray frames).
    pub channels: usize,
    /// Height `H` in pixels (the axis of a glimpse location's `row`).
    pub height: usize,
    /// Width `W` in pixels (the axis of a glimpse location's `col`).
    pub width: usize,
}

impl FrameShape {
    /// A `channels x height x width` frame.
    pub fn new(channels: usize, height: usize, width: usize) -> Self {
        Self {
            channels,
            height,
            width,
        }
    }

    /// Values in one frame, `C * H * W`.
    pub fn len(&self) -> usize {
        self.channels * self.height * self.width
    }

    /// Whether a frame holds no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Values in one channel plane, `H * W`.
    pub fn plane_len(&self) -> usize {
        self.height * self.width
    }

    /// The same frame with `channels` channels (e.g. `k` stacked gray frames).
    ///
    /// ```
    /// use gbac_spaces::FrameShape;
    ///
    /// assert_eq!(FrameShape::new(1, 84, 84).with_channels(4), FrameShape::new(4, 84, 84));
    /// ```
    pub fn with_channels(self, channels: usize) -> Self {
        Self { channels, ..self }
    }

    /// `[C, H, W]`.
    pub fn dims(&self) -> [usize; 3] {
        [self.channels, self.height, self.width]
    }
}

impl fmt::Display for FrameShape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}x{}x{}", self.channels, self.height, self.width)
    }
}
