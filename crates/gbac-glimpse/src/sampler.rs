//! Uniformly random glimpse locations, for the PPO Random baseline (spec §4).

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};

/// A seeded source of locations drawn uniformly from `[-1, 1]^2`.
///
/// The stream depends only on the seed (xoshiro256++, the same on every platform), so a run with
/// random glimpses is reproducible.
///
/// ```
/// use gbac_glimpse::LocationSampler;
///
/// let mut a = LocationSampler::new(7);
/// let mut b = LocationSampler::new(7);
/// let mut batch = [[0.0; 2]; 8];
/// a.fill(&mut batch);
/// assert_eq!(batch[0], b.sample());
/// assert!(batch.iter().flatten().all(|v| (-1.0..=1.0).contains(v)));
/// ```
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LocationSampler {
    rng: Xoshiro256PlusPlus,
}

impl LocationSampler {
    /// A sampler whose stream is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
        }
    }

    /// One location `[row, col]`, each coordinate uniform on `[-1, 1]`.
    pub fn sample(&mut self) -> [f32; 2] {
        [
            self.rng.random_range(-1.0..=1.0),
            self.rng.random_range(-1.0..=1.0),
        ]
    }

    /// Fills `locations` with fresh samples, in order.
    pub fn fill(&mut self, locations: &mut [[f32; 2]]) {
        for location in locations {
            *location = self.sample();
        }
    }
}

impl Iterator for LocationSampler {
    type Item = [f32; 2];

    fn next(&mut self) -> Option<[f32; 2]> {
        Some(self.sample())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_stream_other_seed_other_stream() {
        let a: Vec<_> = LocationSampler::new(1).take(64).collect();
        let b: Vec<_> = LocationSampler::new(1).take(64).collect();
        let c: Vec<_> = LocationSampler::new(2).take(64).collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn samples_cover_the_square_uniformly() {
        let n = 40_000;
        let mut quadrants = [0usize; 4];
        let mut sum = [0.0f64; 2];
        for [r, c] in LocationSampler::new(3).take(n) {
            assert!((-1.0..=1.0).contains(&r) && (-1.0..=1.0).contains(&c));
            quadrants[usize::from(r >= 0.0) * 2 + usize::from(c >= 0.0)] += 1;
            sum[0] += f64::from(r);
            sum[1] += f64::from(c);
        }
        for count in quadrants {
            // Expected n/4 = 10,000 with a standard deviation of ~87.
            assert!((count as f64 - 10_000.0).abs() < 500.0, "{quadrants:?}");
        }
        for s in sum {
            // Mean 0, standard deviation of the mean sqrt(1/3 / n) ~ 0.003.
            assert!((s / n as f64).abs() < 0.02, "{sum:?}");
        }
    }
}
