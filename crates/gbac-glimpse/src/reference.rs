//! A deliberately straightforward retina, written the way the paper's code works: for each
//! sample and each patch, copy the patch out of the frame, then average-pool the copy.
//!
//! It exists to check the fast [`Retina`](crate::Retina) against an independent
//! formulation and to measure how much faster the fast path is (`cargo bench --bench
//! glimpse`). It allocates per patch and validates nothing beyond what indexing does: use
//! [`Retina`](crate::Retina) for real work.

use crate::config::{FrameShape, RetinaConfig};
use crate::pixel::Pixel;

/// Glimpses of `frames` (`[B, C, H, W]`) at `locations`, laid out `[B, P * C, g, g]`.
///
/// # Panics
/// If `frames` is shorter than `locations.len()` frames, or the configuration does not fit
/// the frame (check it with [`Retina::new`](crate::Retina::new) first).
///
/// ```
/// use gbac_glimpse::{reference, FrameShape, Retina, RetinaConfig};
///
/// let (config, shape) = (RetinaConfig::new(20, 2), FrameShape::new(1, 64, 64));
/// let frame: Vec<u8> = (0..64 * 64).map(|i| (i * 7 % 256) as u8).collect();
/// let slow = reference::extract(&config, shape, &frame, &[[0.3, -0.6]]);
/// let fast = Retina::new(&config, shape).unwrap().extract(&frame, &[[0.3, -0.6]]).unwrap();
/// assert!(slow.iter().zip(&fast).all(|(a, b)| (a - b).abs() < 1e-6));
/// ```
pub fn extract<P: Pixel>(
    config: &RetinaConfig,
    shape: FrameShape,
    frames: &[P],
    locations: &[[f32; 2]],
) -> Vec<f32> {
    let FrameShape {
        channels,
        height,
        width,
    } = shape;
    let g = config.glimpse_size;
    let mut glimpses = Vec::new();
    for (b, location) in locations.iter().enumerate() {
        let frame = &frames[b * shape.len()..(b + 1) * shape.len()];
        for i in 0..config.num_patches {
            let factor = config.scale.pow(i as u32);
            let side = g * factor;
            let [row0, col0, _, _] = patch_box(*location, side, height, width);
            // Copy the patch out of the frame ...
            let mut patch = vec![0.0f32; channels * side * side];
            for c in 0..channels {
                for y in 0..side {
                    for x in 0..side {
                        patch[(c * side + y) * side + x] =
                            frame[(c * height + row0 + y) * width + col0 + x].to_f32();
                    }
                }
            }
            // ... then average-pool it by `factor` and scale it.
            for c in 0..channels {
                for y in 0..g {
                    for x in 0..g {
                        let mut sum = 0.0f64;
                        for dy in 0..factor {
                            for dx in 0..factor {
                                let py = y * factor + dy;
                                let px = x * factor + dx;
                                sum += f64::from(patch[(c * side + py) * side + px]);
                            }
                        }
                        let mean = sum / (factor * factor) as f64;
                        glimpses.push((mean / f64::from(P::FULL_SCALE)) as f32);
                    }
                }
            }
        }
    }
    glimpses
}

/// The box `[row_start, col_start, row_end, col_end)` of a patch of `side` at `location`,
/// shifted inside a `height x width` frame (spec §2).
///
/// ```
/// assert_eq!(gbac_glimpse::reference::patch_box([0.0, 0.0], 40, 210, 160), [84, 59, 124, 99]);
/// ```
pub fn patch_box(location: [f32; 2], side: usize, height: usize, width: usize) -> [usize; 4] {
    let start = |l: f32, extent: usize| -> usize {
        let l = l.clamp(-1.0, 1.0);
        let centre = 0.5 * (l + 1.0) * (extent - 1) as f32;
        let mut start = (centre - (side / 2) as f32).trunc() as i64;
        if start < 0 {
            start = 0;
        }
        if start as usize + side > extent {
            start = (extent - side) as i64;
        }
        start as usize
    };
    let row = start(location[0], height);
    let col = start(location[1], width);
    [row, col, row + side, col + side]
}
