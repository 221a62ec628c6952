//! Each bad input gives its documented error, with a message that says how to fix it.

use gbac_glimpse::{FrameShape, GlimpseError, Retina, RetinaConfig};

fn atari() -> FrameShape {
    FrameShape::new(1, 210, 160)
}

#[test]
fn a_largest_patch_larger_than_the_frame_is_refused_with_the_size_that_fits() {
    let err = Retina::new(&RetinaConfig::new(80, 3), atari()).unwrap_err();
    assert_eq!(
        err.to_string(),
        "3 patches of 80 need 320 pixels, the frame is 210x160; at most 40 fits with 3 patches"
    );
    // The paper's maxima fit exactly, one more pixel does not.
    for (patches, max, shape) in [
        (1, 160, atari()),
        (2, 80, atari()),
        (3, 40, atari()),
        (4, 20, atari()),
        (1, 96, FrameShape::new(1, 96, 96)),
        (2, 48, FrameShape::new(1, 96, 96)),
        (3, 24, FrameShape::new(1, 96, 96)),
    ] {
        assert!(Retina::new(&RetinaConfig::new(max, patches), shape).is_ok());
        let err = Retina::new(&RetinaConfig::new(max + 1, patches), shape).unwrap_err();
        assert!(
            matches!(err, GlimpseError::DoesNotFit { max_glimpse_size, .. } if max_glimpse_size == max),
            "{err}"
        );
    }
}

#[test]
fn too_many_patches_name_the_patch_count_that_fits() {
    let err = Retina::new(&RetinaConfig::new(1, 9), atari()).unwrap_err();
    assert_eq!(
        err.to_string(),
        "9 patches of 1 need 256 pixels, the frame is 210x160; \
         no glimpse size fits with 9 patches; use at most 8 patch(es)"
    );
    let err = Retina::new(&RetinaConfig::new(1, 200), atari()).unwrap_err();
    assert!(
        err.to_string().contains("more pixels than a usize counts"),
        "{err}"
    );
    assert!(err.to_string().contains("use at most 8 patch(es)"), "{err}");
}

#[test]
fn zero_sizes_are_refused_by_name() {
    let cases = [
        (RetinaConfig::new(0, 3), atari(), "glimpse_size"),
        (RetinaConfig::new(40, 0), atari(), "num_patches"),
        (
            RetinaConfig::new(4, 1),
            FrameShape::new(0, 210, 160),
            "frame channels",
        ),
        (
            RetinaConfig::new(4, 1),
            FrameShape::new(1, 0, 160),
            "frame height",
        ),
        (
            RetinaConfig::new(4, 1),
            FrameShape::new(1, 210, 0),
            "frame width",
        ),
    ];
    for (config, shape, name) in cases {
        let err = Retina::new(&config, shape).unwrap_err();
        assert_eq!(err, GlimpseError::ZeroSize { what: name });
        assert_eq!(
            err.to_string(),
            format!("{name} is 0; it must be at least 1")
        );
    }
}

#[test]
fn a_scale_below_two_is_refused() {
    for scale in [0, 1] {
        let err = Retina::new(&RetinaConfig::new(40, 3).with_scale(scale), atari()).unwrap_err();
        assert_eq!(err, GlimpseError::ScaleTooSmall { scale });
        assert!(err.to_string().contains("at least 2"));
    }
}

#[test]
fn a_frame_buffer_of_the_wrong_length_is_an_error_not_a_panic() {
    let retina = Retina::new(&RetinaConfig::new(40, 3), atari()).unwrap();
    let frames = vec![0u8; 2 * 33_600 - 1];
    let err = retina.extract(&frames, &[[0.0, 0.0]; 2]).unwrap_err();
    assert_eq!(
        err.to_string(),
        "the frame buffer holds 67199 values, but 2 location(s) need 2 frame(s) of 1x210x160 \
         = 67200 values (layout [batch, channels, height, width])"
    );
    // One frame too many is just as wrong.
    let frames = vec![0u8; 3 * 33_600];
    assert!(matches!(
        retina.extract(&frames, &[[0.0, 0.0]; 2]),
        Err(GlimpseError::FrameBufferLength { batch: 2, .. })
    ));
}

#[test]
fn an_output_buffer_of_the_wrong_length_is_an_error_and_stays_untouched() {
    let retina = Retina::new(&RetinaConfig::new(40, 3), atari()).unwrap();
    let frames = vec![9u8; 33_600];
    let mut out = vec![-1.0; 4_799];
    let err = retina
        .extract_into(&frames, &[[0.0, 0.0]], &mut out)
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "the output buffer holds 4799 values, but 1 glimpse(s) of 4800 values need 4800; \
         size it with `Retina::output_len(1)`"
    );
    assert!(out.iter().all(|&v| v == -1.0));
    let err = retina
        .par_extract_into(&frames, &[[0.0, 0.0]], &mut out)
        .unwrap_err();
    assert!(matches!(err, GlimpseError::OutputBufferLength { .. }));
}

#[test]
fn a_nan_location_is_an_error_naming_its_index() {
    let retina = Retina::new(&RetinaConfig::new(40, 3), atari()).unwrap();
    let frames = vec![0u8; 3 * 33_600];
    let locations = [[0.0, 0.0], [0.5, f32::NAN], [0.0, 0.0]];
    let mut out = vec![-1.0; retina.output_len(3)];
    let err = retina
        .extract_into(&frames, &locations, &mut out)
        .unwrap_err();
    assert!(matches!(err, GlimpseError::NanLocation { index: 1, .. }));
    assert_eq!(
        err.to_string(),
        "location 1 is [0.5, NaN]: a NaN coordinate has no place in the frame; \
         check the policy that produced it"
    );
    // Nothing was written, not even the valid glimpse before it.
    assert!(out.iter().all(|&v| v == -1.0));
    assert!(retina.try_boxes([f32::NAN, 0.0]).is_err());
    assert!(
        std::panic::catch_unwind(|| retina.boxes([f32::NAN, 0.0])).is_err(),
        "boxes panics as documented"
    );
}

#[test]
fn an_empty_batch_is_fine() {
    let retina = Retina::new(&RetinaConfig::new(40, 3), atari()).unwrap();
    assert!(retina.extract::<u8>(&[], &[]).unwrap().is_empty());
}
