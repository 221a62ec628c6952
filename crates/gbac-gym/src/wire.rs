//! The worker protocol's wire format, the Rust half (the Python half is
//! `python/gbac_worker.py`): opcodes, the records a worker replies with, and their
//! encodings.
//!
//! Request: `u32 length | u8 opcode | body`; reply: `u32 length | u8 status | body`, all
//! little-endian.

use gbac_envs::{Action, ActionSpace, EnvError, EpisodeStats, FrameShape};
use serde::Deserialize;

pub(crate) const PROTOCOL: u32 = 3;
pub(crate) const OP_HELLO: u8 = 0;
pub(crate) const OP_MAKE: u8 = 1;
pub(crate) const OP_RESET: u8 = 2;
pub(crate) const OP_STEP: u8 = 3;
pub(crate) const OP_CLOSE: u8 = 4;
pub(crate) const OP_SAVE: u8 = 5;
pub(crate) const OP_LOAD: u8 = 6;
pub(crate) const STATUS_OK: u8 = 0;

/// Bytes of a step record before its frame: `<dBBiBdQ`.
pub(crate) const STEP_RECORD: usize = 31;
/// Bytes of a reset record before its frame: `<i`.
pub(crate) const RESET_RECORD: usize = 4;

/// How a worker lays out its frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Layout {
    /// `[H, W, C]`, as gymnasium's image observations.
    Hwc,
    /// `[C, H, W]`, as envpool's Atari observations and gbac's frames.
    Chw,
}

/// What a worker says of a game it made.
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct GameSpec {
    pub slot: u32,
    pub layout: Layout,
    pub shape: Vec<usize>,
    pub action: ActionJson,
    pub meanings: Vec<String>,
    /// Whether the game's state can be saved (every game the worker hosts: by ALE's saved
    /// state or by replay).
    #[serde(default)]
    pub savable: bool,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub(crate) enum ActionJson {
    Discrete { discrete: usize },
    Box { low: Vec<f32>, high: Vec<f32> },
}

impl GameSpec {
    /// The frame shape as gbac's `[C, H, W]`.
    pub fn observation_spec(&self) -> Result<FrameShape, EnvError> {
        let dims = match (self.layout, self.shape.as_slice()) {
            (Layout::Hwc, &[h, w, c]) => (c, h, w),
            (Layout::Hwc, &[h, w]) => (1, h, w),
            (Layout::Chw, &[c, h, w]) => (c, h, w),
            _ => {
                return Err(EnvError::Backend(format!(
                    "the worker's game has observations of shape {:?}; gbac needs images",
                    self.shape
                )));
            }
        };
        Ok(FrameShape::new(dims.0, dims.1, dims.2))
    }

    /// The action space.
    pub fn action_space(&self) -> Result<ActionSpace, EnvError> {
        match &self.action {
            ActionJson::Discrete { discrete } => Ok(ActionSpace::Discrete(*discrete)),
            ActionJson::Box { low, high } => {
                Ok(ActionSpace::continuous(low.clone(), high.clone())?)
            }
        }
    }
}

/// A step's result besides its frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StepRecord {
    pub reward: f32,
    pub terminated: bool,
    pub truncated: bool,
    pub lives: Option<u32>,
    pub episode: Option<EpisodeStats>,
}

impl StepRecord {
    /// A step record's first [`STEP_RECORD`] bytes (`<dBBiBdQ`: reward, terminated,
    /// truncated, lives, episode flag, episode return, episode length).
    pub fn decode(r: &[u8]) -> Self {
        let f64_at = |i: usize| f64::from_le_bytes(r[i..i + 8].try_into().expect("8 bytes"));
        let lives = i32::from_le_bytes(r[10..14].try_into().expect("4 bytes"));
        let length = u64::from_le_bytes(r[23..31].try_into().expect("8 bytes"));
        Self {
            reward: f64_at(0) as f32,
            terminated: r[8] != 0,
            truncated: r[9] != 0,
            lives: u32::try_from(lives).ok(),
            episode: (r[14] != 0).then(|| EpisodeStats {
                episode_return: f64_at(15),
                length,
            }),
        }
    }
}

/// The body of a step request: the number of steps, then per step its slot and action
/// (`i32` index, or `f32` components).
pub(crate) fn encode_steps(buf: &mut Vec<u8>, items: &[(u32, Action<'_>)]) {
    buf.extend_from_slice(&(items.len() as u32).to_le_bytes());
    for (slot, action) in items {
        buf.extend_from_slice(&slot.to_le_bytes());
        match action {
            Action::Discrete(a) => buf.extend_from_slice(&(*a as i32).to_le_bytes()),
            Action::Continuous(v) => {
                for x in *v {
                    buf.extend_from_slice(&x.to_le_bytes());
                }
            }
        }
    }
}

/// What the reads of one reply need to know of each slot.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SlotShape {
    pub spec: FrameShape,
    pub layout: Layout,
}

/// Copies a frame from the worker's layout into gbac's `[C, H, W]`.
pub(crate) fn copy_frame(shape: SlotShape, src: &[u8], dst: &mut [u8]) {
    let spec = shape.spec;
    match (shape.layout, spec.channels) {
        (Layout::Chw, _) | (_, 1) => dst.copy_from_slice(src),
        (Layout::Hwc, 3) => {
            let (r, gb) = dst.split_at_mut(spec.plane_len());
            let (g, b) = gb.split_at_mut(spec.plane_len());
            deinterleave3(src, r, g, b);
        }
        (Layout::Hwc, c) => hwc_to_chw(c, src, dst),
    }
}

/// `[H, W, C]` to `[C, H, W]`, one byte at a time: the general case, and the reference the
/// three-channel fast path is tested against.
fn hwc_to_chw(channels: usize, src: &[u8], dst: &mut [u8]) {
    let plane = dst.len() / channels;
    for (p, px) in src.chunks_exact(channels).enumerate() {
        for (ch, &v) in px.iter().enumerate() {
            dst[ch * plane + p] = v;
        }
    }
}

/// Splits interleaved RGB pixels into three planes of `r.len()` pixels each.
///
/// An index loop the compiler turns into byte shuffles where the CPU has AVX2 (detected at
/// run time; SSE2 alone has no byte shuffle, and there it stays a byte at a time): a 210x160
/// frame took 2-6 us against 110-160 us, and Pong's frames pass here once per env step.
fn deinterleave3(src: &[u8], r: &mut [u8], g: &mut [u8], b: &mut [u8]) {
    #[inline(always)]
    fn split(src: &[u8], r: &mut [u8], g: &mut [u8], b: &mut [u8]) {
        let n = r.len();
        let (src, g, b) = (&src[..3 * n], &mut g[..n], &mut b[..n]);
        for i in 0..n {
            r[i] = src[3 * i];
            g[i] = src[3 * i + 1];
            b[i] = src[3 * i + 2];
        }
    }
    assert!(g.len() == r.len() && b.len() == r.len() && src.len() == 3 * r.len());
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx2")]
        fn avx2(src: &[u8], r: &mut [u8], g: &mut [u8], b: &mut [u8]) {
            split(src, r, g, b);
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { avx2(src, r, g, b) };
        }
    }
    split(src, r, g, b);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_record_decodes_field_by_field() {
        let mut r = Vec::new();
        r.extend_from_slice(&1.5f64.to_le_bytes());
        r.extend_from_slice(&[1, 0]);
        r.extend_from_slice(&(-1i32).to_le_bytes());
        r.push(1);
        r.extend_from_slice(&(-21.0f64).to_le_bytes());
        r.extend_from_slice(&3_300u64.to_le_bytes());
        assert_eq!(r.len(), STEP_RECORD);
        let record = StepRecord::decode(&r);
        assert_eq!(
            record,
            StepRecord {
                reward: 1.5,
                terminated: true,
                truncated: false,
                lives: None,
                episode: Some(EpisodeStats {
                    episode_return: -21.0,
                    length: 3_300
                }),
            }
        );
    }

    #[test]
    fn steps_encode_slot_then_action() {
        let mut buf = Vec::new();
        encode_steps(
            &mut buf,
            &[
                (2, Action::Discrete(5)),
                (7, Action::Continuous(&[0.5, -1.0])),
            ],
        );
        let mut want = 2u32.to_le_bytes().to_vec();
        want.extend_from_slice(&2u32.to_le_bytes());
        want.extend_from_slice(&5i32.to_le_bytes());
        want.extend_from_slice(&7u32.to_le_bytes());
        want.extend_from_slice(&0.5f32.to_le_bytes());
        want.extend_from_slice(&(-1.0f32).to_le_bytes());
        assert_eq!(buf, want);
    }

    #[test]
    fn hwc_frames_become_chw() {
        let shape = SlotShape {
            spec: FrameShape::new(3, 1, 2),
            layout: Layout::Hwc,
        };
        let mut dst = [0u8; 6];
        copy_frame(shape, &[1, 2, 3, 4, 5, 6], &mut dst);
        assert_eq!(dst, [1, 4, 2, 5, 3, 6]);
    }

    #[test]
    fn the_rgb_fast_path_moves_the_bytes_of_the_general_one() {
        // A full Atari frame and lengths around the shuffles' block sizes, odd ones included.
        for (h, w) in [
            (210, 160),
            (1, 1),
            (1, 31),
            (3, 11),
            (2, 32),
            (5, 33),
            (96, 96),
        ] {
            let src: Vec<u8> = (0..3 * h * w).map(|i| (i * 37 % 251) as u8).collect();
            let shape = SlotShape {
                spec: FrameShape::new(3, h, w),
                layout: Layout::Hwc,
            };
            let (mut fast, mut plain) = (vec![0u8; src.len()], vec![0u8; src.len()]);
            copy_frame(shape, &src, &mut fast);
            hwc_to_chw(3, &src, &mut plain);
            assert_eq!(fast, plain, "{h}x{w}");
        }
    }
}
