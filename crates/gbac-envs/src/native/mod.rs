//! Native active-perception tasks: pure Rust, deterministic under a seed, rendered at
//! Atari size (210x160) unless configured otherwise.
//!
//! - [`Catch`]: catch a small falling ball with a paddle; discrete actions. A small glimpse
//!   must follow the ball to score.
//! - [`Cue`]: a small symbol in a fixed corner says which action pays; the diagnostic task
//!   of the location policy (only a glimpse at the corner beats chance).
//! - [`Pursuit`]: steer a cursor onto a moving target; continuous actions, exercising the
//!   Gaussian-policy path that CarRacing uses.

mod catch;
mod cue;
mod pursuit;

pub use catch::{Catch, CatchConfig};
pub use cue::{Cue, CueConfig};
pub use pursuit::{Pursuit, PursuitConfig};

/// Fills the rectangle `[row, row + h) x [col, col + w)` of a `width`-wide plane with
/// `value`, clipped to the plane.
fn fill_rect(
    plane: &mut [u8],
    width: usize,
    [row, col]: [usize; 2],
    [h, w]: [usize; 2],
    value: u8,
) {
    let height = plane.len() / width;
    let (row_end, col_end) = ((row + h).min(height), (col + w).min(width));
    for r in row.min(row_end)..row_end {
        plane[r * width + col.min(col_end)..r * width + col_end].fill(value);
    }
}
