//! The retina: glimpse boxes and batched extraction.

use crate::config::{FrameShape, RetinaConfig};
use crate::error::GlimpseError;
use crate::pixel::Pixel;

/// Bytes of frame pixels each parallel task reads at least (see `par_extract_into`).
#[cfg(feature = "rayon")]
const PAR_MIN_BYTES: usize = 256 * 1024;

/// A patch box `[row_start, col_start, row_end, col_end)` in frame pixels.
pub type PatchBox = [usize; 4];

/// Geometry of one patch, fixed for a retina.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Patch {
    side: usize,
    half: usize,
    factor: usize,
}

/// Cuts glimpses out of frames of one shape (spec §2).
///
/// A location `[row, col]` lies in `[-1, 1]^2`: `[-1, -1]` is the top-left corner, `[0, 0]`
/// the centre, `row` runs down the height axis. Coordinates outside `[-1, 1]` are clamped
/// to it (infinities included); a NaN coordinate is an error.
///
/// Patch `i` (side `s_i = g * scale^i`) starts at
/// `trunc(0.5 * (row + 1) * (H - 1) - s_i / 2)` (integer `s_i / 2`, computed in `f32`),
/// likewise for the column with `W`, and is then shifted, neither clipped nor padded, to lie
/// inside the frame. It is average-pooled by `scale^i` to `g x g`. A glimpse is laid out
/// `[P * C, g, g]`, patch-major (all channels of patch 0 first).
///
/// ```
/// use gbac_glimpse::{FrameShape, Retina, RetinaConfig};
///
/// # fn main() -> Result<(), gbac_glimpse::GlimpseError> {
/// let retina = Retina::new(&RetinaConfig::new(40, 3), FrameShape::new(1, 210, 160))?;
/// assert_eq!(
///     retina.boxes([0.0, 0.0]),
///     vec![[84, 59, 124, 99], [64, 39, 144, 119], [24, 0, 184, 160]]
/// );
///
/// let frames = vec![255u8; 2 * 210 * 160];
/// let glimpses = retina.extract(&frames, &[[0.0, 0.0], [-1.0, 0.5]])?;
/// assert_eq!(glimpses.len(), 2 * 3 * 40 * 40);
/// assert!(glimpses.iter().all(|&v| (v - 1.0).abs() < 1e-6));
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Retina {
    config: RetinaConfig,
    frame: FrameShape,
    patches: Vec<Patch>,
}

impl Retina {
    /// A retina for frames of `frame`'s shape.
    ///
    /// # Errors
    /// [`GlimpseError::ZeroSize`] for a zero glimpse size, patch count or frame dimension,
    /// [`GlimpseError::ScaleTooSmall`] for a scale below 2, and [`GlimpseError::DoesNotFit`]
    /// when the largest patch is larger than the frame's shorter side; the message gives the
    /// largest size that fits.
    pub fn new(config: &RetinaConfig, frame: FrameShape) -> Result<Self, GlimpseError> {
        let zero = [
            (config.glimpse_size, "glimpse_size"),
            (config.num_patches, "num_patches"),
            (frame.channels, "frame channels"),
            (frame.height, "frame height"),
            (frame.width, "frame width"),
        ];
        if let Some(&(_, what)) = zero.iter().find(|(size, _)| *size == 0) {
            return Err(GlimpseError::ZeroSize { what });
        }
        if config.scale < 2 {
            return Err(GlimpseError::ScaleTooSmall {
                scale: config.scale,
            });
        }
        let shorter = frame.height.min(frame.width);
        match config.largest_side() {
            Some(side) if side <= shorter => {}
            largest => {
                let (max_glimpse_size, max_patches) = fitting(config, shorter);
                return Err(GlimpseError::DoesNotFit {
                    num_patches: config.num_patches,
                    glimpse_size: config.glimpse_size,
                    largest_side: largest.unwrap_or(usize::MAX),
                    height: frame.height,
                    width: frame.width,
                    max_glimpse_size,
                    max_patches,
                });
            }
        }
        let patches = (0..config.num_patches)
            .map(|i| {
                // Cannot overflow: the largest side fits the frame.
                let factor = config.scale.pow(i as u32);
                let side = config.glimpse_size * factor;
                Patch {
                    side,
                    half: side / 2,
                    factor,
                }
            })
            .collect();
        Ok(Self {
            config: *config,
            frame,
            patches,
        })
    }

    /// The configuration this retina was built from.
    pub fn config(&self) -> &RetinaConfig {
        &self.config
    }

    /// The shape of the frames it reads.
    pub fn frame_shape(&self) -> FrameShape {
        self.frame
    }

    /// Shape of one glimpse, `[P * C, g, g]`.
    ///
    /// ```
    /// # use gbac_glimpse::{FrameShape, Retina, RetinaConfig};
    /// let retina = Retina::new(&RetinaConfig::new(20, 3), FrameShape::new(3, 96, 96)).unwrap();
    /// assert_eq!(retina.glimpse_shape(), [9, 20, 20]);
    /// ```
    pub fn glimpse_shape(&self) -> [usize; 3] {
        let g = self.config.glimpse_size;
        [self.config.num_patches * self.frame.channels, g, g]
    }

    /// Values in one glimpse, `P * C * g^2`.
    pub fn glimpse_len(&self) -> usize {
        self.config.pixels_per_glimpse(self.frame.channels)
    }

    /// Length of the output buffer for `batch` glimpses.
    pub fn output_len(&self, batch: usize) -> usize {
        batch * self.glimpse_len()
    }

    /// The patch boxes `[row_start, col_start, row_end, col_end)` of a glimpse at `location`,
    /// smallest patch first. Every box lies inside the frame.
    ///
    /// # Panics
    /// If a coordinate is NaN; [`Retina::try_boxes`] returns an error instead.
    ///
    /// ```
    /// # use gbac_glimpse::{FrameShape, Retina, RetinaConfig};
    /// let retina = Retina::new(&RetinaConfig::new(40, 2), FrameShape::new(1, 96, 96)).unwrap();
    /// // Shifted inside the frame, not clipped: every box keeps its side.
    /// assert_eq!(retina.boxes([-0.5, 0.99]), vec![[3, 56, 43, 96], [0, 16, 80, 96]]);
    /// // Out-of-range coordinates are clamped.
    /// assert_eq!(retina.boxes([-7.0, 1.0]), retina.boxes([-1.0, 1.0]));
    /// ```
    pub fn boxes(&self, location: [f32; 2]) -> Vec<PatchBox> {
        match self.try_boxes(location) {
            Ok(boxes) => boxes,
            Err(err) => panic!("{err}"),
        }
    }

    /// The patch boxes of a glimpse at `location`, as [`Retina::boxes`].
    ///
    /// # Errors
    /// [`GlimpseError::NanLocation`] if a coordinate is NaN.
    pub fn try_boxes(&self, location: [f32; 2]) -> Result<Vec<PatchBox>, GlimpseError> {
        check_location(0, location)?;
        let centre = self.centre(location);
        Ok(self
            .patches
            .iter()
            .map(|patch| {
                let [r, c] = self.origin(centre, patch);
                [r, c, r + patch.side, c + patch.side]
            })
            .collect())
    }

    /// Glimpses of a batch of frames, one location per frame.
    ///
    /// `frames` holds `locations.len()` frames laid out `[B, C, H, W]`; the result is laid out
    /// `[B, P * C, g, g]`. For `u8` frames a value is the mean of its pixels / 255, for `f32`
    /// frames the plain mean.
    ///
    /// # Errors
    /// [`GlimpseError::FrameBufferLength`] if `frames` does not hold exactly one frame per
    /// location, [`GlimpseError::NanLocation`] if a coordinate is NaN.
    ///
    /// ```
    /// # use gbac_glimpse::{FrameShape, Retina, RetinaConfig};
    /// // CarRacing's normalised frames are f32 and take no /255.
    /// let retina = Retina::new(&RetinaConfig::new(40, 2), FrameShape::new(1, 96, 96)).unwrap();
    /// let frame = vec![-0.5f32; 96 * 96];
    /// let glimpse = retina.extract(&frame, &[[0.1, -0.2]]).unwrap();
    /// assert_eq!(glimpse, vec![-0.5; 2 * 40 * 40]);
    /// ```
    pub fn extract<P: Pixel>(
        &self,
        frames: &[P],
        locations: &[[f32; 2]],
    ) -> Result<Vec<f32>, GlimpseError> {
        let mut out = vec![0.0; self.output_len(locations.len())];
        self.extract_into(frames, locations, &mut out)?;
        Ok(out)
    }

    /// As [`Retina::extract`], into a caller's buffer of [`Retina::output_len`] values;
    /// allocates nothing. On error `out` is left untouched.
    ///
    /// # Errors
    /// As [`Retina::extract`], and [`GlimpseError::OutputBufferLength`] if `out` is not
    /// exactly `output_len(locations.len())` long.
    ///
    /// ```
    /// # use gbac_glimpse::{FrameShape, Retina, RetinaConfig};
    /// let retina = Retina::new(&RetinaConfig::new(20, 2), FrameShape::new(1, 84, 84)).unwrap();
    /// let frames = vec![51u8; 4 * 84 * 84];
    /// let locations = [[0.0, 0.0], [1.0, 1.0], [-1.0, 0.3], [0.5, -0.5]];
    /// let mut out = vec![0.0; retina.output_len(locations.len())];
    /// retina.extract_into(&frames, &locations, &mut out).unwrap();
    /// assert!(out.iter().all(|&v| (v - 0.2).abs() < 1e-6));
    /// ```
    pub fn extract_into<P: Pixel>(
        &self,
        frames: &[P],
        locations: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), GlimpseError> {
        self.check_batch(frames.len(), locations, out.len())?;
        let frame_len = self.frame.len();
        let glimpse_len = self.glimpse_len();
        for ((frame, &location), glimpse) in frames
            .chunks_exact(frame_len)
            .zip(locations)
            .zip(out.chunks_exact_mut(glimpse_len))
        {
            self.glimpse_unchecked(frame, location, glimpse);
        }
        Ok(())
    }

    /// As [`Retina::extract_into`], with the batch split over rayon's thread pool.
    ///
    /// Gives exactly the same values as the single-threaded path. Each task reads at least
    /// 256 KiB of pixels (8 glimpses of 3 patches of 40 on an Atari frame), since waking
    /// another core costs about as much as a few glimpses; a batch too small to split that
    /// way runs on the calling thread.
    ///
    /// # Errors
    /// As [`Retina::extract_into`].
    ///
    /// ```
    /// # use gbac_glimpse::{FrameShape, Retina, RetinaConfig};
    /// let retina = Retina::new(&RetinaConfig::new(40, 3), FrameShape::new(1, 210, 160)).unwrap();
    /// let frames: Vec<u8> = (0..8 * 210 * 160).map(|i| (i % 251) as u8).collect();
    /// let locations = vec![[0.25, -0.75]; 8];
    /// let mut parallel = vec![0.0; retina.output_len(8)];
    /// retina.par_extract_into(&frames, &locations, &mut parallel).unwrap();
    /// assert_eq!(parallel, retina.extract(&frames, &locations).unwrap());
    /// ```
    #[cfg(feature = "rayon")]
    pub fn par_extract_into<P: Pixel>(
        &self,
        frames: &[P],
        locations: &[[f32; 2]],
        out: &mut [f32],
    ) -> Result<(), GlimpseError> {
        use rayon::prelude::*;
        self.check_batch(frames.len(), locations, out.len())?;
        // Waking another core costs tens of microseconds, as much as a few glimpses: give
        // each task at least PAR_MIN_BYTES of pixels to read, and keep batches too small to
        // split on the calling thread.
        let bytes_per_glimpse = self.pixels_read() * std::mem::size_of::<P>();
        let min_len = PAR_MIN_BYTES.div_ceil(bytes_per_glimpse).max(1);
        if locations.len() < 2 * min_len {
            return self.extract_into(frames, locations, out);
        }
        frames
            .par_chunks_exact(self.frame.len())
            .zip(locations.par_iter())
            .zip(out.par_chunks_exact_mut(self.glimpse_len()))
            .with_min_len(min_len)
            .for_each(|((frame, &location), glimpse)| {
                self.glimpse_unchecked(frame, location, glimpse);
            });
        Ok(())
    }

    /// Frame pixels one glimpse reads: every channel of every patch.
    #[cfg(feature = "rayon")]
    fn pixels_read(&self) -> usize {
        self.frame.channels * self.patches.iter().map(|p| p.side * p.side).sum::<usize>()
    }

    fn check_batch(
        &self,
        frames_len: usize,
        locations: &[[f32; 2]],
        out_len: usize,
    ) -> Result<(), GlimpseError> {
        let batch = locations.len();
        let expected = batch * self.frame.len();
        if frames_len != expected {
            return Err(GlimpseError::FrameBufferLength {
                got: frames_len,
                expected,
                batch,
                shape: self.frame,
            });
        }
        let expected = self.output_len(batch);
        if out_len != expected {
            return Err(GlimpseError::OutputBufferLength {
                got: out_len,
                expected,
                batch,
                glimpse_len: self.glimpse_len(),
            });
        }
        for (index, &location) in locations.iter().enumerate() {
            check_location(index, location)?;
        }
        Ok(())
    }

    /// One glimpse of one frame; lengths and location already checked.
    #[inline]
    fn glimpse_unchecked<P: Pixel>(&self, frame: &[P], location: [f32; 2], out: &mut [f32]) {
        let plane_len = self.frame.height * self.frame.width;
        let g2 = self.config.glimpse_size * self.config.glimpse_size;
        let centre = self.centre(location);
        let mut pooled = out.chunks_exact_mut(g2);
        for patch in &self.patches {
            let origin = self.origin(centre, patch);
            for plane in frame.chunks_exact(plane_len) {
                let dst = pooled
                    .next()
                    .expect("output sized for every patch and channel");
                P::pool_square(plane, self.frame.width, origin, patch.factor, dst);
            }
        }
    }

    /// The location's centre in frame coordinates, `0.5 * (l + 1) * (extent - 1)`, in `f32`
    /// as the paper's code computes it.
    #[inline]
    fn centre(&self, location: [f32; 2]) -> [f32; 2] {
        let extents = [self.frame.height, self.frame.width];
        std::array::from_fn(|axis| {
            let l = location[axis].clamp(-1.0, 1.0);
            0.5 * (l + 1.0) * (extents[axis] - 1) as f32
        })
    }

    /// Top-left corner of `patch` around `centre`, shifted inside the frame.
    #[inline]
    fn origin(&self, centre: [f32; 2], patch: &Patch) -> [usize; 2] {
        let extents = [self.frame.height, self.frame.width];
        std::array::from_fn(|axis| {
            // `as` saturates, and every start below 0 is shifted to 0 anyway.
            let start = (centre[axis] - patch.half as f32).trunc().max(0.0) as usize;
            start.min(extents[axis] - patch.side)
        })
    }
}

fn check_location(index: usize, location: [f32; 2]) -> Result<(), GlimpseError> {
    if location.iter().any(|v| v.is_nan()) {
        return Err(GlimpseError::NanLocation { index, location });
    }
    Ok(())
}

/// The largest glimpse size that fits with the configured patches, and the largest number of
/// patches that fits at all, for a frame whose shorter side is `shorter`.
fn fitting(config: &RetinaConfig, shorter: usize) -> (usize, usize) {
    let max_glimpse_size = config
        .pool_factor(config.num_patches - 1)
        .map_or(0, |factor| shorter / factor);
    let max_patches = (1..)
        .take_while(|&p| {
            config
                .pool_factor(p - 1)
                .is_some_and(|factor| factor <= shorter)
        })
        .last()
        .unwrap_or(0);
    (max_glimpse_size, max_patches)
}
