//! Frames on the host, as the environments produced them.

use gbac_glimpse::FrameShape;

use crate::NetworkError;

/// A batch of frames as the envs produced them, `[N, C, H, W]` (or `[T, B, C, H, W]`).
///
/// `u8` frames are scaled by 1/255 on their way in; `f32` frames (CarRacing's normalised
/// observations, spec §6) are taken as they are.
#[derive(Debug, Clone, Copy)]
pub enum Frames<'a> {
    /// Raw pixels.
    U8(&'a [u8]),
    /// Already-normalised values.
    F32(&'a [f32]),
}

impl Frames<'_> {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            Self::U8(f) => f.len(),
            Self::F32(f) => f.len(),
        }
    }

    /// Whether there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Check that these are `envs` frames of `shape`.
    pub fn check(&self, envs: usize, shape: FrameShape) -> Result<(), NetworkError> {
        let frame = shape.len();
        if self.len() != envs * frame {
            return Err(NetworkError::FrameLength {
                expected: envs * frame,
                got: self.len(),
                envs,
                frame,
                shape: format!("{}x{}x{}", shape.channels, shape.height, shape.width),
            });
        }
        Ok(())
    }
}
