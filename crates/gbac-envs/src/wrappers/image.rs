//! Frame transforms: grayscale, area resize, frame stacking.

use crate::env::{Env, Reset, Step};
use crate::error::EnvError;
use crate::space::{Action, ActionSpace, FrameShape};
use crate::wrappers::{forward_internals, inner_access};

/// How RGB becomes gray.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GrayscaleMethod {
    /// OpenCV's `cvtColor(RGB2GRAY)`: `0.299 R + 0.587 G + 0.114 B` in 15-bit fixed point
    /// (the coefficients of OpenCV 4 and 5 for 8-bit images), rounded. What the paper's code
    /// used (through gymnasium 0.x); the default.
    #[default]
    OpenCv,
    /// gymnasium 1.x's `GrayscaleObservation`: `0.2125 R + 0.7154 G + 0.0721 B` in `f64`,
    /// truncated.
    Gymnasium,
}

/// Converts one frame's RGB planes to a gray plane with `method`.
///
/// ```
/// use gbac_envs::wrappers::{gray_plane, GrayscaleMethod};
///
/// let (r, g, b) = ([255u8, 0, 0, 10], [0u8, 255, 0, 20], [0u8, 0, 255, 30]);
/// let mut gray = [0u8; 4];
/// gray_plane(GrayscaleMethod::OpenCv, &r, &g, &b, &mut gray);
/// assert_eq!(gray, [76, 150, 29, 18]);
/// gray_plane(GrayscaleMethod::Gymnasium, &r, &g, &b, &mut gray);
/// assert_eq!(gray, [54, 182, 18, 18]);
/// ```
///
/// # Panics
/// If the four slices differ in length.
pub fn gray_plane(method: GrayscaleMethod, r: &[u8], g: &[u8], b: &[u8], out: &mut [u8]) {
    assert!(r.len() == out.len() && g.len() == out.len() && b.len() == out.len());
    match method {
        GrayscaleMethod::OpenCv => {
            // OpenCV's 8-bit coefficients, scaled by 2^15 (they sum to 32768). Its older
            // 14-bit ones (4899, 9617, 1868) differ by one level on ~1.5% of pixels.
            const R: u32 = 9798;
            const G: u32 = 19235;
            const B: u32 = 3735;
            for (((o, &r), &g), &b) in out.iter_mut().zip(r).zip(g).zip(b) {
                *o = ((u32::from(r) * R + u32::from(g) * G + u32::from(b) * B + (1 << 14)) >> 15)
                    as u8;
            }
        }
        GrayscaleMethod::Gymnasium => {
            for (((o, &r), &g), &b) in out.iter_mut().zip(r).zip(g).zip(b) {
                let y = f64::from(r) * 0.2125 + f64::from(g) * 0.7154 + f64::from(b) * 0.0721;
                *o = y as u8;
            }
        }
    }
}

/// Turns RGB observations (`[3, H, W]`) into gray ones (`[1, H, W]`).
#[derive(Debug)]
pub struct Grayscale<E> {
    inner: E,
    method: GrayscaleMethod,
    gray: Vec<u8>,
}

impl<E: Env> Grayscale<E> {
    /// Wraps `inner`, converting with `method`.
    ///
    /// # Errors
    /// [`EnvError::Config`] unless `inner` observes 3 channels.
    pub fn new(inner: E, method: GrayscaleMethod) -> Result<Self, EnvError> {
        let spec = inner.observation_spec();
        if spec.channels != 3 {
            return Err(EnvError::Config(format!(
                "Grayscale needs RGB observations of 3 channels, got {spec}"
            )));
        }
        Ok(Self {
            inner,
            method,
            gray: vec![0; spec.plane_len()],
        })
    }

    inner_access!();
}

fn to_gray<'a>(method: GrayscaleMethod, rgb: &[u8], gray: &'a mut [u8]) -> &'a [u8] {
    let n = gray.len();
    gray_plane(method, &rgb[..n], &rgb[n..2 * n], &rgb[2 * n..], gray);
    gray
}

impl<E: Env> Env for Grayscale<E> {
    fn save_state(&self) -> Option<Vec<u8>> {
        self.inner.save_state()
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        self.inner.load_state(state)
    }

    forward_internals!();

    fn observation_spec(&self) -> FrameShape {
        FrameShape {
            channels: 1,
            ..self.inner.observation_spec()
        }
    }

    fn action_space(&self) -> &ActionSpace {
        self.inner.action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        let reset = self.inner.reset(seed)?;
        Ok(Reset {
            observation: to_gray(self.method, reset.observation, &mut self.gray),
            info: reset.info,
        })
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        let step = self.inner.step(action)?;
        Ok(Step {
            observation: to_gray(self.method, step.observation, &mut self.gray),
            ..step
        })
    }
}

/// One entry of an area-interpolation table: source index `src` contributes `weight` to
/// destination index `dst`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AreaWeight {
    dst: usize,
    src: usize,
    weight: f32,
}

/// OpenCV's `INTER_AREA` downscaling of one `u8` plane, operation for operation: `f32`
/// weights from `f64` cell geometry, per-row horizontal sums, vertical accumulation,
/// rounding half to even.
///
/// Verified pixel-exact against OpenCV 5.1 for 210x160 to 84x84. OpenCV takes a separate
/// integer path when both ratios are whole numbers (e.g. 168x168 to 84x84); there this
/// gives the exact mean rounded half to even, which can differ from that path by one level
/// on exact halves.
///
/// ```
/// use gbac_envs::wrappers::AreaResize;
///
/// let resize = AreaResize::new([4, 4], [2, 2]).unwrap();
/// let src = [0u8, 2, 4, 6, 0, 2, 4, 6, 10, 10, 20, 20, 10, 10, 20, 20];
/// let mut dst = [0u8; 4];
/// resize.apply(&src, &mut dst);
/// assert_eq!(dst, [1, 5, 10, 20]);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct AreaResize {
    src: [usize; 2],
    dst: [usize; 2],
    rows: Vec<AreaWeight>,
    cols: Vec<AreaWeight>,
}

impl AreaResize {
    /// A resize from `[height, width]` to `[height, width]`.
    ///
    /// # Errors
    /// [`EnvError::Config`] for a zero size or an upscale on either axis (area
    /// interpolation only shrinks).
    pub fn new(src: [usize; 2], dst: [usize; 2]) -> Result<Self, EnvError> {
        if src.contains(&0) || dst.contains(&0) || dst[0] > src[0] || dst[1] > src[1] {
            return Err(EnvError::Config(format!(
                "area resize shrinks a frame: cannot go from {}x{} to {}x{}",
                src[0], src[1], dst[0], dst[1]
            )));
        }
        Ok(Self {
            src,
            dst,
            rows: area_table(src[0], dst[0]),
            cols: area_table(src[1], dst[1]),
        })
    }

    /// Output `[height, width]`.
    pub fn output_size(&self) -> [usize; 2] {
        self.dst
    }

    /// Resizes one plane, `src` of `H * W` values into `dst` of `h * w`.
    ///
    /// # Panics
    /// If the slices do not have the sizes given to [`AreaResize::new`].
    pub fn apply(&self, src: &[u8], dst: &mut [u8]) {
        let [src_h, src_w] = self.src;
        let [_, dst_w] = self.dst;
        assert_eq!(src.len(), src_h * src_w, "source plane size");
        assert_eq!(dst.len(), self.dst[0] * dst_w, "destination plane size");
        let mut row_sum = vec![0.0f32; dst_w];
        let mut acc = vec![0.0f32; dst_w];
        let mut current = self.rows[0].dst;
        for entry in &self.rows {
            row_sum.fill(0.0);
            let row = &src[entry.src * src_w..(entry.src + 1) * src_w];
            for col in &self.cols {
                row_sum[col.dst] += f32::from(row[col.src]) * col.weight;
            }
            if entry.dst != current {
                store_row(&acc, &mut dst[current * dst_w..(current + 1) * dst_w]);
                for (a, &s) in acc.iter_mut().zip(&row_sum) {
                    *a = entry.weight * s;
                }
                current = entry.dst;
            } else {
                for (a, &s) in acc.iter_mut().zip(&row_sum) {
                    *a += entry.weight * s;
                }
            }
        }
        store_row(&acc, &mut dst[current * dst_w..(current + 1) * dst_w]);
    }
}

fn store_row(acc: &[f32], out: &mut [u8]) {
    for (o, &a) in out.iter_mut().zip(acc) {
        // OpenCV's saturate_cast<uchar>(float): round half to even, then saturate.
        *o = a.round_ties_even().clamp(0.0, 255.0) as u8;
    }
}

/// OpenCV's `computeResizeAreaTab` for one axis.
fn area_table(src: usize, dst: usize) -> Vec<AreaWeight> {
    // As cv::resize derives it: scale = 1 / (dst / src), in f64.
    let scale = 1.0 / (dst as f64 / src as f64);
    let mut table = Vec::with_capacity(2 * src);
    for d in 0..dst {
        let fs1 = d as f64 * scale;
        let fs2 = fs1 + scale;
        let cell = scale.min(src as f64 - fs1);
        let s2 = (fs2.floor() as usize).min(src - 1);
        let s1 = (fs1.ceil() as usize).min(s2);
        if s1 as f64 - fs1 > 1e-3 {
            table.push(AreaWeight {
                dst: d,
                src: s1 - 1,
                weight: ((s1 as f64 - fs1) / cell) as f32,
            });
        }
        for s in s1..s2 {
            table.push(AreaWeight {
                dst: d,
                src: s,
                weight: (1.0 / cell) as f32,
            });
        }
        if fs2 - s2 as f64 > 1e-3 {
            table.push(AreaWeight {
                dst: d,
                src: s2,
                weight: ((fs2 - s2 as f64).min(1.0).min(cell) / cell) as f32,
            });
        }
    }
    table
}

/// Resizes every channel of the observations with OpenCV's area interpolation (the
/// paper's optional 84x84).
#[derive(Debug)]
pub struct Resize<E> {
    inner: E,
    resize: AreaResize,
    out: Vec<u8>,
}

impl<E: Env> Resize<E> {
    /// Wraps `inner`, resizing to `[height, width]`.
    ///
    /// # Errors
    /// As [`AreaResize::new`].
    pub fn new(inner: E, size: [usize; 2]) -> Result<Self, EnvError> {
        let spec = inner.observation_spec();
        let resize = AreaResize::new([spec.height, spec.width], size)?;
        Ok(Self {
            inner,
            resize,
            out: vec![0; spec.channels * size[0] * size[1]],
        })
    }

    inner_access!();
}

fn resize_frame<'a>(resize: &AreaResize, src: &[u8], out: &'a mut [u8]) -> &'a [u8] {
    let [h, w] = resize.src;
    let [dh, dw] = resize.dst;
    for (s, d) in src.chunks_exact(h * w).zip(out.chunks_exact_mut(dh * dw)) {
        resize.apply(s, d);
    }
    out
}

impl<E: Env> Env for Resize<E> {
    fn save_state(&self) -> Option<Vec<u8>> {
        self.inner.save_state()
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        self.inner.load_state(state)
    }

    forward_internals!();

    fn observation_spec(&self) -> FrameShape {
        let [height, width] = self.resize.dst;
        FrameShape {
            height,
            width,
            ..self.inner.observation_spec()
        }
    }

    fn action_space(&self) -> &ActionSpace {
        self.inner.action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        let reset = self.inner.reset(seed)?;
        Ok(Reset {
            observation: resize_frame(&self.resize, reset.observation, &mut self.out),
            info: reset.info,
        })
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        let step = self.inner.step(action)?;
        Ok(Step {
            observation: resize_frame(&self.resize, step.observation, &mut self.out),
            ..step
        })
    }
}

/// Stacks the last `k` frames along channels, oldest first: `[k * C, H, W]` (the PPO
/// baseline's 4 frames). A reset fills the stack with the first frame.
#[derive(Debug)]
pub struct FrameStack<E> {
    inner: E,
    k: usize,
    stack: Vec<u8>,
}

impl<E: Env> FrameStack<E> {
    /// Wraps `inner`, stacking `k` frames.
    ///
    /// # Errors
    /// [`EnvError::Config`] if `k` is 0.
    pub fn new(inner: E, k: usize) -> Result<Self, EnvError> {
        if k == 0 {
            return Err(EnvError::Config("FrameStack needs k of at least 1".into()));
        }
        let len = inner.observation_spec().len();
        Ok(Self {
            inner,
            k,
            stack: vec![0; k * len],
        })
    }

    inner_access!();
}

impl<E: Env> Env for FrameStack<E> {
    fn save_state(&self) -> Option<Vec<u8>> {
        crate::state::nest(&(&self.stack,), self.inner.save_state())
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        let ((stack,), inner) = crate::state::unnest(state, "FrameStack")?;
        self.inner.load_state(inner)?;
        let stack: Vec<u8> = stack;
        if stack.len() != self.stack.len() {
            return Err(EnvError::State(format!(
                "FrameStack: {} values saved, {} expected",
                stack.len(),
                self.stack.len()
            )));
        }
        self.stack = stack;
        Ok(())
    }

    forward_internals!();

    fn observation_spec(&self) -> FrameShape {
        let spec = self.inner.observation_spec();
        FrameShape {
            channels: self.k * spec.channels,
            ..spec
        }
    }

    fn action_space(&self) -> &ActionSpace {
        self.inner.action_space()
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        let reset = self.inner.reset(seed)?;
        for slot in self.stack.chunks_exact_mut(reset.observation.len()) {
            slot.copy_from_slice(reset.observation);
        }
        Ok(Reset {
            observation: &self.stack,
            info: reset.info,
        })
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        let step = self.inner.step(action)?;
        let len = step.observation.len();
        self.stack.copy_within(len.., 0);
        let newest = self.stack.len() - len;
        self.stack[newest..].copy_from_slice(step.observation);
        Ok(Step {
            observation: &self.stack,
            ..step
        })
    }
}
