//! Invariants of the retina for any valid configuration and any location.

use gbac_glimpse::{FrameShape, Retina, RetinaConfig, reference};
use proptest::prelude::*;

/// A valid retina and a frame shape it fits, with room to spare on either axis.
fn retina() -> impl Strategy<Value = (RetinaConfig, FrameShape)> {
    (
        1usize..=24,
        1usize..=4,
        2usize..=3,
        1usize..=3,
        0usize..=40,
        0usize..=40,
    )
        .prop_map(
            |(glimpse_size, num_patches, scale, channels, extra_h, extra_w)| {
                let config = RetinaConfig::new(glimpse_size, num_patches).with_scale(scale);
                let side = config.largest_side().unwrap();
                (
                    config,
                    FrameShape::new(channels, side + extra_h, side + extra_w),
                )
            },
        )
}

/// Any location, mostly inside `[-1, 1]^2`, sometimes far outside it.
fn location() -> impl Strategy<Value = [f32; 2]> {
    let coordinate = prop_oneof![
        8 => -1.0f32..=1.0,
        1 => -50.0f32..=50.0,
        1 => prop::sample::select(vec![-1.0, 0.0, 1.0, f32::INFINITY, f32::NEG_INFINITY]),
    ];
    [coordinate.clone(), coordinate]
}

fn frames(shape: FrameShape, batch: usize, seed: u32) -> Vec<u8> {
    let mut state = seed;
    (0..batch * shape.len())
        .map(|_| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 24) as u8
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn every_box_lies_inside_the_frame_with_its_full_side(
        (config, shape) in retina(),
        location in location(),
    ) {
        let retina = Retina::new(&config, shape).unwrap();
        let boxes = retina.boxes(location);
        prop_assert_eq!(boxes.len(), config.num_patches);
        for (i, &[r0, c0, r1, c1]) in boxes.iter().enumerate() {
            let side = config.glimpse_size * config.scale.pow(i as u32);
            prop_assert_eq!(r1 - r0, side);
            prop_assert_eq!(c1 - c0, side);
            prop_assert!(r1 <= shape.height && c1 <= shape.width, "{:?} in {}", boxes, shape);
        }
    }

    #[test]
    fn patches_are_nested_or_pushed_against_the_same_edges(
        (config, shape) in retina(),
        location in location(),
    ) {
        // A larger patch covers the smaller one unless both were shifted, and shifting only
        // ever pushes a larger patch further towards the edge it crossed.
        let retina = Retina::new(&config, shape).unwrap();
        let boxes = retina.boxes(location);
        for pair in boxes.windows(2) {
            let (inner, outer) = (pair[0], pair[1]);
            prop_assert!(
                outer[0] <= inner[0] && outer[1] <= inner[1] && outer[2] >= inner[2] && outer[3] >= inner[3],
                "{:?}",
                boxes
            );
        }
    }

    #[test]
    fn boxes_agree_with_the_reference_formulation(
        (config, shape) in retina(),
        location in location(),
    ) {
        let retina = Retina::new(&config, shape).unwrap();
        for (i, got) in retina.boxes(location).into_iter().enumerate() {
            let side = config.patch_side(i).unwrap();
            prop_assert_eq!(got, reference::patch_box(location, side, shape.height, shape.width));
        }
    }

    #[test]
    fn glimpses_agree_with_the_straightforward_port(
        (config, shape) in retina(),
        locations in prop::collection::vec(location(), 1..4),
        seed in any::<u32>(),
    ) {
        let retina = Retina::new(&config, shape).unwrap();
        let frames = frames(shape, locations.len(), seed);
        let fast = retina.extract(&frames, &locations).unwrap();
        let slow = reference::extract(&config, shape, &frames, &locations);
        prop_assert_eq!(fast.len(), slow.len());
        for (a, b) in fast.iter().zip(&slow) {
            prop_assert!((a - b).abs() <= 1e-6, "{} vs {}", a, b);
        }
        // ... and the float path is the same means without the /255.
        let float_frames: Vec<f32> = frames.iter().map(|&p| f32::from(p)).collect();
        let float = retina.extract(&float_frames, &locations).unwrap();
        for (a, b) in float.iter().zip(&fast) {
            prop_assert!((a / 255.0 - b).abs() <= 1e-6, "{} vs {}", a, b);
        }
    }

    #[test]
    fn glimpse_values_are_means_within_the_pixel_range(
        (config, shape) in retina(),
        location in location(),
        seed in any::<u32>(),
    ) {
        let retina = Retina::new(&config, shape).unwrap();
        let frame = frames(shape, 1, seed);
        let glimpse = retina.extract(&frame, &[location]).unwrap();
        prop_assert_eq!(glimpse.len(), retina.glimpse_len());
        prop_assert!(glimpse.iter().all(|v| (0.0..=1.0).contains(v)));
    }
}

#[test]
fn a_constant_frame_gives_a_constant_glimpse_for_each_pixel_value() {
    let retina = Retina::new(&RetinaConfig::new(40, 3), FrameShape::new(1, 210, 160)).unwrap();
    for value in [0u8, 1, 127, 254, 255] {
        let frame = vec![value; 210 * 160];
        let glimpse = retina.extract(&frame, &[[0.4, -0.9]]).unwrap();
        let want = f32::from(value) / 255.0;
        assert!(glimpse.iter().all(|&v| (v - want).abs() < 1e-6), "{value}");
    }
}

#[test]
fn large_pooling_factors_use_wide_enough_sums() {
    // Pooling factors of 32 (beyond a 16-bit sum of 255s) and a side wider than the kernel's
    // strip of 512 columns still give exact means.
    let config = RetinaConfig::new(3, 6);
    let shape = FrameShape::new(1, 96, 700);
    let retina = Retina::new(&config, shape).unwrap();
    let frame = vec![255u8; shape.len()];
    let glimpse = retina.extract(&frame, &[[0.0, 0.0]]).unwrap();
    assert!(glimpse.iter().all(|&v| (v - 1.0).abs() < 1e-6));

    let config = RetinaConfig::new(2, 2).with_scale(600);
    let shape = FrameShape::new(2, 1200, 1300);
    let retina = Retina::new(&config, shape).unwrap();
    let frames = frames(shape, 1, 9);
    let fast = retina.extract(&frames, &[[0.2, 0.7]]).unwrap();
    let slow = reference::extract(&config, shape, &frames, &[[0.2, 0.7]]);
    for (a, b) in fast.iter().zip(&slow) {
        assert!((a - b).abs() <= 1e-6, "{a} vs {b}");
    }
}

#[test]
fn the_top_left_corner_of_a_frame_is_reached() {
    // A frame that is 0 everywhere except a 2x2 block at its top-left corner.
    let shape = FrameShape::new(1, 84, 84);
    let retina = Retina::new(&RetinaConfig::new(4, 2), shape).unwrap();
    let mut frame = vec![0u8; shape.len()];
    for (r, c) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
        frame[r * 84 + c] = 255;
    }
    let glimpse = retina.extract(&frame, &[[-1.0, -1.0]]).unwrap();
    // Patch 0 (4x4 at the corner, unpooled) sees the block in its top-left 2x2 ...
    assert_eq!(&glimpse[..8], &[1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0]);
    // ... patch 1 (8x8 pooled by 2) sees it as one full pixel.
    assert_eq!(glimpse[16], 1.0);
    assert!(glimpse[17..].iter().all(|&v| v == 0.0));
}
