//! The retina against the golden vectors of the paper's code
//! (`tests/fixtures/retina-golden.json`, inside this package: the retina part of the golden vectors).

use approx::assert_abs_diff_eq;
use gbac_glimpse::{FrameShape, Retina, RetinaConfig, reference};
use serde::Deserialize;

#[derive(Deserialize)]
struct Golden {
    retina: Vec<RetinaCase>,
}

#[derive(Deserialize)]
struct RetinaCase {
    channels: usize,
    height: usize,
    width: usize,
    frame_seed: u32,
    glimpse_size: usize,
    num_patches: usize,
    scale: usize,
    location: [f32; 2],
    boxes: Vec<[usize; 4]>,
    glimpse: Vec<f32>,
}

impl RetinaCase {
    fn config(&self) -> RetinaConfig {
        RetinaConfig::new(self.glimpse_size, self.num_patches).with_scale(self.scale)
    }

    fn shape(&self) -> FrameShape {
        FrameShape::new(self.channels, self.height, self.width)
    }

    /// The fixture's frame generator: an LCG over pixels in `C, H, W` order, top byte.
    fn frame(&self) -> Vec<u8> {
        let mut state = self.frame_seed;
        (0..self.shape().len())
            .map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (state >> 24) as u8
            })
            .collect()
    }

    fn name(&self) -> String {
        format!(
            "{}p x {} on {} at {:?}",
            self.num_patches,
            self.glimpse_size,
            self.shape(),
            self.location
        )
    }
}

fn cases() -> Vec<RetinaCase> {
    // Compiled in: the test binary reads no path that moves with the checkout.
    let text = include_str!("fixtures/retina-golden.json");
    let golden: Golden = serde_json::from_str(text).expect("golden fixture parses");
    assert_eq!(golden.retina.len(), 11, "every retina case is read");
    golden.retina
}

#[test]
fn boxes_match_the_golden_vectors() {
    for case in cases() {
        let retina = Retina::new(&case.config(), case.shape()).unwrap();
        assert_eq!(retina.boxes(case.location), case.boxes, "{}", case.name());
    }
}

#[test]
fn glimpses_match_the_golden_vectors() {
    for case in cases() {
        let retina = Retina::new(&case.config(), case.shape()).unwrap();
        let frame = case.frame();
        let glimpse = retina.extract(&frame, &[case.location]).unwrap();
        assert_eq!(glimpse.len(), case.glimpse.len(), "{}", case.name());
        for (got, want) in glimpse.iter().zip(&case.glimpse) {
            assert_abs_diff_eq!(*got, *want, epsilon = 1e-6);
        }
    }
}

#[test]
fn reference_port_matches_the_golden_vectors() {
    for case in cases() {
        let frame = case.frame();
        let glimpse = reference::extract(&case.config(), case.shape(), &frame, &[case.location]);
        for (got, want) in glimpse.iter().zip(&case.glimpse) {
            assert_abs_diff_eq!(*got, *want, epsilon = 1e-6);
        }
    }
}

#[test]
fn batched_and_parallel_paths_match_one_at_a_time() {
    // All cases of one shape and config, batched, in both paths.
    for case in cases() {
        let retina = Retina::new(&case.config(), case.shape()).unwrap();
        let frame = case.frame();
        let locations = [case.location, [0.0, 0.0], case.location, [-0.3, 0.8]];
        let frames: Vec<u8> = frame
            .iter()
            .copied()
            .cycle()
            .take(4 * frame.len())
            .collect();
        let batched = retina.extract(&frames, &locations).unwrap();
        let mut parallel = vec![f32::NAN; retina.output_len(4)];
        retina
            .par_extract_into(&frames, &locations, &mut parallel)
            .unwrap();
        assert_eq!(batched, parallel, "{}", case.name());
        let n = retina.glimpse_len();
        for (b, &location) in locations.iter().enumerate() {
            let one = retina.extract(&frame, &[location]).unwrap();
            assert_eq!(&batched[b * n..(b + 1) * n], &one[..], "{}", case.name());
        }
        assert_eq!(&batched[..n], &batched[2 * n..3 * n]);
    }
}
