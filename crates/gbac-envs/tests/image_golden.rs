//! Grayscale and 84x84 resize against OpenCV's own output
//! (`tests/fixtures/wrappers-golden.json`, inside this package).

use gbac_envs::wrappers::{AreaResize, Grayscale, GrayscaleMethod, Resize, gray_plane};
use gbac_envs::{Env, FrameShape};
use serde::Deserialize;

#[derive(Deserialize)]
struct Golden {
    opencv: String,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    kind: String,
    seed: u32,
    height: usize,
    width: usize,
    gray: Vec<u8>,
    gray_resized_84x84: Option<Vec<u8>>,
}

impl Case {
    /// The fixture's RGB frame, converted from its `H, W, C` order to planes `[3, H, W]`.
    fn rgb_planes(&self) -> Vec<u8> {
        let (h, w) = (self.height, self.width);
        let mut hwc = vec![0u8; h * w * 3];
        match self.kind.as_str() {
            "lcg" => {
                let mut state = self.seed;
                for p in &mut hwc {
                    state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    *p = (state >> 24) as u8;
                }
            }
            "pattern" => {
                for y in 0..h {
                    for x in 0..w {
                        let px = &mut hwc[(y * w + x) * 3..][..3];
                        px[0] = ((3 * x + y) % 256) as u8;
                        px[1] = ((5 * y) % 256) as u8;
                        px[2] = (((x / 8 + y / 8) % 2 * 200 + self.seed as usize) % 256) as u8;
                    }
                }
            }
            other => panic!("unknown frame kind {other}"),
        }
        let mut planes = vec![0u8; h * w * 3];
        for i in 0..h * w {
            for c in 0..3 {
                planes[c * h * w + i] = hwc[i * 3 + c];
            }
        }
        planes
    }

    fn name(&self) -> String {
        format!(
            "{} seed {} {}x{}",
            self.kind, self.seed, self.height, self.width
        )
    }
}

fn golden() -> Golden {
    // Compiled in: the test binary reads no path that moves with the checkout.
    let text = include_str!("fixtures/wrappers-golden.json");
    serde_json::from_str(text).expect("wrappers fixture parses")
}

fn mismatches(got: &[u8], want: &[u8]) -> Vec<(usize, u8, u8)> {
    got.iter()
        .zip(want)
        .enumerate()
        .filter(|(_, (g, w))| g != w)
        .map(|(i, (&g, &w))| (i, g, w))
        .collect()
}

#[test]
fn opencv_grayscale_matches_cvtcolor_exactly() {
    let golden = golden();
    assert_eq!(golden.opencv, "5.1.0");
    assert_eq!(golden.cases.len(), 8);
    for case in &golden.cases {
        let planes = case.rgb_planes();
        let n = case.height * case.width;
        let mut gray = vec![0u8; n];
        gray_plane(
            GrayscaleMethod::OpenCv,
            &planes[..n],
            &planes[n..2 * n],
            &planes[2 * n..],
            &mut gray,
        );
        let bad = mismatches(&gray, &case.gray);
        assert!(
            bad.is_empty(),
            "{}: {} pixels differ, e.g. {:?}",
            case.name(),
            bad.len(),
            &bad[..bad.len().min(5)]
        );
    }
}

#[test]
fn area_resize_to_84x84_matches_inter_area_exactly() {
    let golden = golden();
    let mut checked = 0;
    for case in &golden.cases {
        let Some(want) = &case.gray_resized_84x84 else {
            continue;
        };
        let resize = AreaResize::new([case.height, case.width], [84, 84]).unwrap();
        let mut out = vec![0u8; 84 * 84];
        resize.apply(&case.gray, &mut out);
        let bad = mismatches(&out, want);
        assert!(
            bad.is_empty(),
            "{}: {} pixels differ, e.g. {:?}",
            case.name(),
            bad.len(),
            &bad[..bad.len().min(5)]
        );
        checked += 1;
    }
    assert_eq!(checked, 4);
}

/// An env that shows one fixed RGB frame.
struct Still {
    frame: Vec<u8>,
    spec: FrameShape,
    space: gbac_envs::ActionSpace,
}

impl Env for Still {
    fn observation_spec(&self) -> FrameShape {
        self.spec
    }
    fn action_space(&self) -> &gbac_envs::ActionSpace {
        &self.space
    }
    fn reset(&mut self, _: Option<u64>) -> Result<gbac_envs::Reset<'_>, gbac_envs::EnvError> {
        Ok(gbac_envs::Reset {
            observation: &self.frame,
            info: Default::default(),
        })
    }
    fn step(
        &mut self,
        _: gbac_envs::Action<'_>,
    ) -> Result<gbac_envs::Step<'_>, gbac_envs::EnvError> {
        Ok(gbac_envs::Step {
            observation: &self.frame,
            reward: 0.0,
            terminated: false,
            truncated: false,
            info: Default::default(),
        })
    }
}

#[test]
fn the_wrapped_stack_gives_the_same_frames_as_the_functions() {
    // Grayscale on the RGB frame first, then the resize of the gray frame, as the paper's
    // stack and the fixture do.
    let golden = golden();
    let case = golden
        .cases
        .iter()
        .find(|c| c.gray_resized_84x84.is_some())
        .unwrap();
    let spec = FrameShape::new(3, case.height, case.width);
    let still = Still {
        frame: case.rgb_planes(),
        spec,
        space: gbac_envs::ActionSpace::Discrete(1),
    };
    let gray = Grayscale::new(still, GrayscaleMethod::OpenCv).unwrap();
    let mut env = Resize::new(gray, [84, 84]).unwrap();
    assert_eq!(env.observation_spec(), FrameShape::new(1, 84, 84));
    let obs = env.reset(None).unwrap().observation.to_vec();
    let bad = mismatches(&obs, case.gray_resized_84x84.as_ref().unwrap());
    assert!(
        bad.is_empty(),
        "{} pixels differ, e.g. {:?}",
        bad.len(),
        &bad[..bad.len().min(5)]
    );
}
