//! A valid-padded convolution with bias and ReLU as one autodiff operation: patches gathered
//! on the host (im2col), one GEMM forward; backward one GEMM for the weights, a column sum for
//! the bias and, only when the input needs it, one GEMM and a scatter (col2im) for the input.
//!
//! Layout: input `[N, C, H, W]`, weight `[O, C, KH, KW]` (burn's and PyTorch's), bias `[O]`,
//! output `[N, O, OH, OW]`, so the fused layer is a drop-in for `relu(conv.forward(x))`.

use std::sync::Arc;

use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::{Autodiff, Flex};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::Tensor;
use burn_flex::FlexTensor;

use super::gemm::{View, matmul};
use super::scratch;
use super::{Inputs, contiguous, flex_tensor, slice};
use crate::frames::Frames;

type Ad = Autodiff<Flex>;

/// The sizes of one convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ConvDims {
    pub n: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub o: usize,
    pub kernel: [usize; 2],
    pub stride: [usize; 2],
}

impl ConvDims {
    pub fn out_hw(&self) -> [usize; 2] {
        [
            (self.h - self.kernel[0]) / self.stride[0] + 1,
            (self.w - self.kernel[1]) / self.stride[1] + 1,
        ]
    }
    /// Output positions per image `OH * OW`.
    fn positions(&self) -> usize {
        let [oh, ow] = self.out_hw();
        oh * ow
    }
    /// Patch length `C * KH * KW`.
    fn patch(&self) -> usize {
        self.c * self.kernel[0] * self.kernel[1]
    }
    fn rows(&self) -> usize {
        self.n * self.positions()
    }
}

/// The images `[start, start + count)` of `images`, each `per` values.
fn images_of<'a>(images: Frames<'a>, start: usize, count: usize, per: usize) -> Frames<'a> {
    let r = start * per..(start + count) * per;
    match images {
        Frames::U8(v) => Frames::U8(&v[r]),
        Frames::F32(v) => Frames::F32(&v[r]),
    }
}

/// The adjoint of [`crate::im2col::im2col`] for `n` images: patch gradients
/// `[n * OH * OW, C * KH * KW]` summed back onto the input `[n, C, H, W]` (`out`, zeroed).
/// The kernel widths gbac uses (3, 4, 8) get fixed-length adds, as im2col's copies do.
fn col2im_into(cols: &[f32], d: &ConvDims, n: usize, out: &mut [f32]) {
    match d.kernel[1] {
        3 => col2im_rows::<3>(cols, d, n, out),
        4 => col2im_rows::<4>(cols, d, n, out),
        8 => col2im_rows::<8>(cols, d, n, out),
        _ => col2im_rows::<0>(cols, d, n, out),
    }
}

/// [`col2im_into`] with the kernel width `KW` known at compile time (`0`: read from `d`).
fn col2im_rows<const KW: usize>(cols: &[f32], d: &ConvDims, n: usize, out: &mut [f32]) {
    let [oh, ow] = d.out_hw();
    let kh = d.kernel[0];
    let kw = if KW == 0 { d.kernel[1] } else { KW };
    let [sh, sw] = d.stride;
    out.fill(0.0);
    let mut row = 0;
    for img in 0..n {
        for oy in 0..oh {
            for ox in 0..ow {
                let mut col = row * d.patch();
                for ch in 0..d.c {
                    let plane = (img * d.c + ch) * d.h * d.w;
                    for ky in 0..kh {
                        let base = plane + (oy * sh + ky) * d.w + ox * sw;
                        out[base..base + kw]
                            .iter_mut()
                            .zip(&cols[col..col + kw])
                            .for_each(|(o, &g)| *o += g);
                        col += kw;
                    }
                }
                row += 1;
            }
        }
    }
}

/// What the backward needs from the forward (its buffers go back to the pool when dropped).
#[derive(Debug)]
pub(crate) struct Tape {
    /// The patches `[N * OH * OW, C * KH * KW]`.
    cols: Vec<f32>,
    /// The output before the layout change, `[N * OH * OW, O]` (its sign is ReLU's mask).
    y: Vec<f32>,
}

impl Drop for Tape {
    fn drop(&mut self) {
        scratch::give(std::mem::take(&mut self.cols));
        scratch::give(std::mem::take(&mut self.y));
    }
}

/// The batch in two halves of whole images, `[(first image, images); 2]`: the work of each
/// half runs on its own thread (both cores here). The split is the same whatever runs it, so
/// results do not depend on the machine's core count.
fn halves(n: usize) -> [(usize, usize); 2] {
    let first = n / 2;
    [(0, first), (first, n - first)]
}

/// Layers of fewer multiply-adds than this run their halves one after the other: waking a
/// second thread costs more than it saves on a rollout step's few glimpses (GBAC's rollout
/// step measured 1.19 ms -> 1.49 ms threaded). The numbers are the same either way.
const PARALLEL_MACS: usize = 1 << 25;

/// Tests run the halves one after the other to compare with the threaded run.
#[cfg(test)]
static SEQUENTIAL: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Runs `f` on both halves: the second on a scoped thread of its own when the layer is large
/// enough (`macs` multiply-adds), else one after the other. A scoped thread rather than
/// rayon's pool: rayon's idle workers spin after a join and slowed the single-threaded work
/// that follows (the `ppo` bench fell from ~780 to ~690 env-steps/s).
fn both<F: Fn(usize) + Sync>(macs: usize, f: F) {
    #[cfg(test)]
    let threads = !SEQUENTIAL.load(std::sync::atomic::Ordering::Relaxed);
    #[cfg(not(test))]
    let threads = true;
    if threads && macs >= PARALLEL_MACS && !super::on_one_thread() {
        std::thread::scope(|s| {
            s.spawn(|| f(1));
            f(0);
        });
    } else {
        f(0);
        f(1);
    }
}

/// A slice of `v` shared by the two halves' closures; each half touches only its own rows.
#[derive(Clone, Copy)]
struct Shared(*mut f32, usize);
// SAFETY: the halves write disjoint ranges of the buffer (whole images each), and the buffer
// outlives `both`, which joins both halves before returning.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Shared {
    fn new(v: &mut [f32]) -> Self {
        Self(v.as_mut_ptr(), v.len())
    }
    /// The range `[start, start + len)`.
    ///
    /// # Safety
    /// No two live results may overlap, and the buffer must outlive them.
    #[allow(clippy::mut_from_ref)]
    unsafe fn range(&self, start: usize, len: usize) -> &mut [f32] {
        assert!(
            start + len <= self.1,
            "fused conv: a half's range is out of bounds"
        );
        // SAFETY: in bounds (checked), and the caller guarantees exclusivity.
        unsafe { std::slice::from_raw_parts_mut(self.0.add(start), len) }
    }
}

/// Output positions a layout pass takes at once: a block's rows of `[positions, O]` (at most
/// 64 channels, 16 KiB) stay in L1 while its `O` planes are read or written 16 in a row.
const LAYOUT_BLOCK: usize = 16;

/// The forward's output pass on `n` images: `y` (`[n * p, O]`, row per position) becomes
/// `relu(y + b)` in place, and the same values are written to `out` as `[n, O, p]` planes.
/// Position blocks of [`LAYOUT_BLOCK`], so both sides are read and written in runs rather than
/// one `p`-strided element at a time; every value is computed as before.
fn bias_relu_to_planes(y: &mut [f32], b: &[f32], n: usize, p: usize, out: &mut [f32]) {
    let o = b.len();
    for img in 0..n {
        let rows = &mut y[img * p * o..(img + 1) * p * o];
        let planes = &mut out[img * o * p..(img + 1) * o * p];
        for start in (0..p).step_by(LAYOUT_BLOCK) {
            let len = LAYOUT_BLOCK.min(p - start);
            let block = &mut rows[start * o..(start + len) * o];
            for row in block.chunks_exact_mut(o) {
                for (v, &bias) in row.iter_mut().zip(b) {
                    *v = (*v + bias).max(0.0);
                }
            }
            for (ch, plane) in planes.chunks_exact_mut(p).enumerate() {
                for (i, dst) in plane[start..start + len].iter_mut().enumerate() {
                    *dst = block[i * o + ch];
                }
            }
        }
    }
}

/// The backward's mask pass on `n` images: the output gradient `src` (`[n, O, p]` planes)
/// masked by ReLU (`y > 0`, `y` as [`bias_relu_to_planes`] left it) into rows `dz`
/// (`[n * p, O]`, every element written), and summed per channel into `db` in row order
/// (the order of the plain pass, so the same bits). Position blocks as in
/// [`bias_relu_to_planes`].
fn masked_rows_from_planes(
    src: &[f32],
    y: &[f32],
    n: usize,
    p: usize,
    dz: &mut [f32],
    db: &mut [f32],
) {
    let o = db.len();
    for img in 0..n {
        let planes = &src[img * o * p..(img + 1) * o * p];
        let (y, dz) = (
            &y[img * p * o..(img + 1) * p * o],
            &mut dz[img * p * o..(img + 1) * p * o],
        );
        for start in (0..p).step_by(LAYOUT_BLOCK) {
            let len = LAYOUT_BLOCK.min(p - start);
            let block = start * o..(start + len) * o;
            let (y, dz) = (&y[block.clone()], &mut dz[block]);
            for (ch, plane) in planes.chunks_exact(p).enumerate() {
                // In a register, and without a branch on the mask: adding `+0.0` for a
                // masked element leaves the sum's bits as they were (it starts at `+0.0`
                // and so never is `-0.0`), so this is the plain pass's sum.
                let mut sum = db[ch];
                for (i, &g) in plane[start..start + len].iter().enumerate() {
                    let at = i * o + ch;
                    let kept = if y[at] > 0.0 { g } else { 0.0 };
                    dz[at] = kept;
                    sum += kept;
                }
                db[ch] = sum;
            }
        }
    }
}

/// Forward on host images: patches (im2col), `relu(cols x W^T + b)`, returned
/// `[N, O, OH, OW]`, and the tape; each half of the batch on its own thread.
pub(crate) fn forward(d: &ConvDims, images: Frames<'_>, w: &[f32], b: &[f32]) -> (Vec<f32>, Tape) {
    let (rows, k, o, p) = (d.rows(), d.patch(), d.o, d.positions());
    let per = d.c * d.h * d.w;
    assert_eq!(images.len(), d.n * per, "fused conv: input size");
    assert_eq!(w.len(), o * k, "fused conv: weight");
    assert_eq!(b.len(), o, "fused conv: bias");
    // Written in full below (patches, then the GEMM without reading its destination).
    let mut cols = scratch::reuse(rows * k);
    let mut y = scratch::reuse(rows * o);
    let mut out = vec![0.0f32; rows * o];
    let (c_all, y_all, o_all) = (
        Shared::new(&mut cols),
        Shared::new(&mut y),
        Shared::new(&mut out),
    );
    let parts = halves(d.n);
    both(rows * k * o, |h| {
        let (start, n) = parts[h];
        if n == 0 {
            return;
        }
        let r = n * p;
        // SAFETY: the halves cover disjoint whole images of each buffer.
        let (cols, y, out) = unsafe {
            (
                c_all.range(start * p * k, r * k),
                y_all.range(start * p * o, r * o),
                o_all.range(start * o * p, n * o * p),
            )
        };
        crate::im2col::im2col_slice(
            images_of(images, start, n, per),
            [n, d.c, d.h, d.w],
            d.kernel,
            d.stride,
            cols,
        );
        matmul(
            r,
            o,
            k,
            y,
            false,
            View::rows(cols, k),
            View::transposed(w, k),
        );
        bias_relu_to_planes(y, b, n, p, out);
    });
    (out, Tape { cols, y })
}

/// Gradients of the weight `[O, K]`, the bias `[O]` and (with `w` given) the input.
pub(crate) struct ConvGrads {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
    pub x: Option<Vec<f32>>,
}

/// Backward on host slices from the output's gradient `[N, O, OH, OW]`; the input's gradient
/// only when `w_for_input` is given. Each half of the batch on its own thread; the halves'
/// weight and bias gradients are summed in a fixed order.
pub(crate) fn backward(
    d: &ConvDims,
    tape: &Tape,
    d_out: &[f32],
    w_for_input: Option<&[f32]>,
) -> ConvGrads {
    let (rows, k, o, p) = (d.rows(), d.patch(), d.o, d.positions());
    assert_eq!(d_out.len(), rows * o, "fused conv: output gradient");
    let per = d.c * d.h * d.w;
    // Written in full by the mask pass.
    let mut dz = scratch::reuse(rows * o);
    let mut dw_parts = [vec![0.0f32; o * k], vec![0.0f32; o * k]];
    let mut db_parts = [vec![0.0f32; o], vec![0.0f32; o]];
    let mut dx = w_for_input.map(|_| vec![0.0f32; d.n * per]);
    let mut dcols = if w_for_input.is_some() {
        scratch::reuse(rows * k)
    } else {
        Vec::new()
    };
    let dz_all = Shared::new(&mut dz);
    let dcols_all = Shared::new(&mut dcols);
    let dx_all = dx.as_mut().map(|v| Shared::new(v));
    let [dw0, dw1] = &mut dw_parts;
    let [db0, db1] = &mut db_parts;
    let (dw_s, db_s) = (
        [Shared::new(dw0), Shared::new(dw1)],
        [Shared::new(db0), Shared::new(db1)],
    );
    let parts = halves(d.n);
    both(rows * k * o, |h| {
        let (start, n) = parts[h];
        if n == 0 {
            return;
        }
        let r = n * p;
        // SAFETY: each half touches its own images' rows, and its own dw / db buffers.
        let (dz, dw, db) = unsafe {
            (
                dz_all.range(start * p * o, r * o),
                dw_s[h].range(0, o * k),
                db_s[h].range(0, o),
            )
        };
        let src_all = &d_out[start * o * p..(start + n) * o * p];
        let y_all = &tape.y[start * p * o..(start + n) * p * o];
        masked_rows_from_planes(src_all, y_all, n, p, dz, db);
        let cols = &tape.cols[start * p * k..(start + n) * p * k];
        matmul(
            o,
            k,
            r,
            dw,
            false,
            View::transposed(dz, o),
            View::rows(cols, k),
        );
        if let (Some(w), Some(dx_all)) = (w_for_input, dx_all) {
            // SAFETY: as above, this half's images only.
            let (dcols, dx) = unsafe {
                (
                    dcols_all.range(start * p * k, r * k),
                    dx_all.range(start * per, n * per),
                )
            };
            matmul(r, k, o, dcols, false, View::rows(dz, o), View::rows(w, k));
            col2im_into(dcols, d, n, dx);
        }
    });
    scratch::give(dz);
    scratch::give(dcols);
    let [mut dw, dw1] = dw_parts;
    dw.iter_mut().zip(&dw1).for_each(|(a, b)| *a += b);
    let [mut db, db1] = db_parts;
    db.iter_mut().zip(&db1).for_each(|(a, b)| *a += b);
    ConvGrads {
        w: dw,
        b: db,
        x: dx,
    }
}

/// The layer's sizes on an input `[N, C, H, W]`, or `None` when the fused op does not cover
/// it (padding, dilation, groups, no bias, a kernel larger than the input).
fn dims_of(conv: &Conv2d, shape: [usize; 4]) -> Option<ConvDims> {
    let [o, c, kh, kw] = conv.weight.dims();
    let [n, c_in, h, w] = shape;
    let plain = conv.dilation == [1, 1]
        && conv.groups == 1
        && matches!(conv.padding, PaddingConfig2d::Valid)
        && conv.bias.is_some();
    (plain && c == c_in && kh <= h && kw <= w && conv.stride.iter().all(|&s| s > 0) && n > 0)
        .then_some(ConvDims {
            n,
            c,
            h,
            w,
            o,
            kernel: [kh, kw],
            stride: conv.stride,
        })
}

#[derive(Debug, Clone)]
struct ConvState {
    dims: ConvDims,
    tape: Arc<Tape>,
    /// The weight, kept for the input's gradient.
    w: FlexTensor,
}

/// Backward of a layer whose input is a tensor that may need a gradient.
#[derive(Debug)]
struct ConvBackward;

/// Backward of a first layer, whose input is data (patches gathered from host images).
#[derive(Debug)]
struct DataConvBackward;

fn register_weight_and_bias(
    grads: &mut Gradients,
    d: &ConvDims,
    g: &mut ConvGrads,
    node_w: Option<NodeId>,
    node_b: Option<NodeId>,
) {
    if let Some(id) = node_w {
        let w = std::mem::take(&mut g.w);
        grads.register::<Flex>(id, flex_tensor(w, [d.o, d.c, d.kernel[0], d.kernel[1]]));
    }
    if let Some(id) = node_b {
        grads.register::<Flex>(id, flex_tensor(std::mem::take(&mut g.b), [d.o]));
    }
}

impl Backward<Flex, 3> for ConvBackward {
    type State = ConvState;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents;
        let d_out = grads.consume::<Flex>(&ops.node);
        let d_out = contiguous(&d_out).expect("fused conv: an f32 output gradient");
        let ConvState { dims, tape, w } = ops.state;
        let w_for_input = node_x.as_ref().map(|_| slice(&w));
        let mut g = backward(&dims, &tape, slice(&d_out), w_for_input);
        register_weight_and_bias(
            grads,
            &dims,
            &mut g,
            node_w.map(|n| n.id),
            node_b.map(|n| n.id),
        );
        if let (Some(node), Some(dx)) = (node_x, g.x) {
            grads.register::<Flex>(node.id, flex_tensor(dx, [dims.n, dims.c, dims.h, dims.w]));
        }
    }
}

impl Backward<Flex, 2> for DataConvBackward {
    type State = ConvState;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_w, node_b] = ops.parents;
        let d_out = grads.consume::<Flex>(&ops.node);
        let d_out = contiguous(&d_out).expect("fused conv: an f32 output gradient");
        let ConvState { dims, tape, .. } = ops.state;
        let mut g = backward(&dims, &tape, slice(&d_out), None);
        register_weight_and_bias(
            grads,
            &dims,
            &mut g,
            node_w.map(|n| n.id),
            node_b.map(|n| n.id),
        );
    }
}

/// The forward of an autodiff layer: with a tape kept for the backward when some input
/// needs a gradient, without one otherwise.
fn run_tracked<BO: Backward<Flex, N, State = ConvState>, const N: usize>(
    kind: OpsKind<BO, Flex, ConvState, NoCheckpointing, N>,
    d: &ConvDims,
    images: Frames<'_>,
    w: FlexTensor,
    b: &FlexTensor,
) -> Tensor<4> {
    let [oh, ow] = d.out_hw();
    let out_shape = [d.n, d.o, oh, ow];
    let (out, tape) = forward(d, images, slice(&w), slice(b));
    let out = match kind {
        OpsKind::Tracked(prep) => {
            let state = ConvState {
                dims: *d,
                tape: Arc::new(tape),
                w,
            };
            prep.finish(state, flex_tensor(out, out_shape))
        }
        OpsKind::UnTracked(prep) => prep.finish(flex_tensor(out, out_shape)),
    };
    Tensor::from_primitive::<Ad>(out)
}

/// `relu(conv.forward(x))` as one operation when `x` and the layer live on burn-flex (with
/// or without autodiff); `None` (take the plain path) otherwise.
pub(crate) fn conv_relu(conv: &Conv2d, x: &Tensor<4>) -> Option<Tensor<4>> {
    if !super::enabled() {
        return None;
    }
    let d = dims_of(conv, x.dims())?;
    let [oh, ow] = d.out_hw();
    let out_shape = [d.n, d.o, oh, ow];
    let weight = conv.weight.val();
    let bias = conv.bias.as_ref()?.val();
    let all = [super::one(x), super::one(&weight), super::one(&bias)];
    match super::inputs(all)? {
        Inputs::Autodiff([x, w, b]) => {
            let [Some(hx), Some(hw), Some(hb)] =
                [x.primitive(), w.primitive(), b.primitive()].map(contiguous)
            else {
                return None;
            };
            let images = Frames::F32(slice(&hx));
            let kind = ConvBackward
                .prepare::<NoCheckpointing>([x.node(), w.node(), b.node()])
                .compute_bound()
                .stateful();
            Some(run_tracked(kind, &d, images, hw, &hb))
        }
        Inputs::Plain(all) => {
            let [Some(hx), Some(hw), Some(hb)] = all.each_ref().map(contiguous) else {
                return None;
            };
            let (out, _) = forward(&d, Frames::F32(slice(&hx)), slice(&hw), slice(&hb));
            Some(Tensor::from_primitive::<Flex>(flex_tensor(out, out_shape)))
        }
    }
}

/// `relu(conv.forward(images))` for host images `[N, C, H, W]` (`shape`), data that needs no
/// gradient, as one operation when the layer lives on burn-flex; `None` otherwise.
pub(crate) fn conv_relu_host(
    conv: &Conv2d,
    images: Frames<'_>,
    shape: [usize; 4],
) -> Option<Tensor<4>> {
    if !super::enabled() {
        return None;
    }
    let d = dims_of(conv, shape)?;
    let [oh, ow] = d.out_hw();
    let out_shape = [d.n, d.o, oh, ow];
    let weight = conv.weight.val();
    let bias = conv.bias.as_ref()?.val();
    match super::inputs([super::one(&weight), super::one(&bias)])? {
        Inputs::Autodiff([w, b]) => {
            let [Some(hw), Some(hb)] = [w.primitive(), b.primitive()].map(contiguous) else {
                return None;
            };
            let kind = DataConvBackward
                .prepare::<NoCheckpointing>([w.node(), b.node()])
                .compute_bound()
                .stateful();
            Some(run_tracked(kind, &d, images, hw, &hb))
        }
        Inputs::Plain(all) => {
            let [Some(hw), Some(hb)] = all.each_ref().map(contiguous) else {
                return None;
            };
            let (out, _) = forward(&d, images, slice(&hw), slice(&hb));
            Some(Tensor::from_primitive::<Flex>(flex_tensor(out, out_shape)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::conv2d;
    use burn::tensor::Device;
    use burn::tensor::TensorData;
    use burn::tensor::activation::relu;
    use rand::rngs::Xoshiro256PlusPlus;
    use rand::{RngExt, SeedableRng};

    fn random(rng: &mut Xoshiro256PlusPlus, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| rng.random_range(-scale..scale)).collect()
    }

    fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    /// `|a - b| <= tol * max(|b|, 0.1 * max|b|)` elementwise.
    fn assert_close(what: &str, a: &[f32], b: &[f32], tol: f32) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            let bound = tol * y.abs().max(0.1 * scale);
            assert!(
                (x - y).abs() <= bound,
                "{what}[{i}]: fused {x} vs reference {y} (bound {bound})"
            );
        }
    }

    fn layer(c: usize, o: usize, kernel: [usize; 2], stride: [usize; 2], seed: u64) -> Conv2d {
        let device = Device::flex().autodiff();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut conv = conv2d([c, o], kernel, stride, 1.0, &mut rng, &device);
        // A non-zero bias, so that ReLU cuts at different places per channel.
        let bias: Vec<f32> = random(&mut rng, o, 0.3);
        conv.bias = Some(burn::module::Param::from_tensor(Tensor::from_data(
            TensorData::new(bias, [o]),
            &device,
        )));
        conv
    }

    /// The output and the gradients of the input, weight and bias, fused against burn's
    /// convolution, under a loss that weighs every output differently.
    fn compare(shape: [usize; 4], o: usize, kernel: [usize; 2], stride: [usize; 2], seed: u64) {
        let device = Device::flex().autodiff();
        let conv = layer(shape[1], o, kernel, stride, seed);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed + 100);
        let x_host = random(&mut rng, shape.iter().product(), 1.0);
        let d = dims_of(&conv, shape).unwrap();
        let [oh, ow] = d.out_hw();
        let weights = random(&mut rng, shape[0] * o * oh * ow, 1.0);
        let run = |fused: bool| {
            let x = Tensor::<4>::from_data(TensorData::new(x_host.clone(), shape), &device)
                .require_grad();
            let y = if fused {
                conv_relu(&conv, &x).expect("the fused path applies on burn-flex")
            } else {
                relu(conv.forward(x.clone()))
            };
            let w = Tensor::<4>::from_data(
                TensorData::new(weights.clone(), [shape[0], o, oh, ow]),
                &device,
            );
            let grads = y.clone().mul(w).sum().backward();
            vec![
                ("y", host(y)),
                ("grad x", host(x.grad(&grads).unwrap())),
                ("grad w", host(conv.weight.val().grad(&grads).unwrap())),
                (
                    "grad b",
                    host(conv.bias.as_ref().unwrap().val().grad(&grads).unwrap()),
                ),
            ]
        };
        let fused = run(true);
        let reference = run(false);
        for ((what, a), (_, b)) in fused.iter().zip(&reference) {
            assert_close(&format!("{what} {shape:?}"), a, b, 1e-5);
        }
    }

    #[test]
    fn the_fused_convolution_matches_burns_with_every_gradient() {
        // The glimpse CNN's second layer, a rectangular kernel and stride, and one image.
        compare([3, 32, 12, 12], 64, [4, 4], [2, 2], 1);
        compare([2, 3, 11, 17], 5, [3, 5], [2, 3], 2);
        compare([1, 2, 7, 7], 4, [3, 3], [1, 1], 3);
        compare([8, 4, 9, 9], 6, [4, 4], [2, 2], 4);
        // An 8-wide kernel (the Nature CNN's first layer), 23 positions: a partial block.
        compare([2, 3, 20, 36], 7, [8, 8], [4, 4], 5);
    }

    /// The layout passes as they were first written, one element at a time: the reference
    /// the blocked passes are held to bit for bit.
    fn planes_by_element(y: &mut [f32], b: &[f32], n: usize, p: usize, out: &mut [f32]) {
        let o = b.len();
        for img in 0..n {
            for pos in 0..p {
                for ch in 0..o {
                    let v = &mut y[(img * p + pos) * o + ch];
                    *v = (*v + b[ch]).max(0.0);
                    out[img * o * p + ch * p + pos] = *v;
                }
            }
        }
    }

    fn rows_by_element(src: &[f32], y: &[f32], n: usize, p: usize, dz: &mut [f32], db: &mut [f32]) {
        let o = db.len();
        dz.fill(0.0);
        for row in 0..n * p {
            let (img, pos) = (row / p, row % p);
            for ch in 0..o {
                if y[row * o + ch] > 0.0 {
                    let g = src[img * o * p + ch * p + pos];
                    dz[row * o + ch] = g;
                    db[ch] += g;
                }
            }
        }
    }

    #[test]
    fn the_blocked_layout_passes_give_the_element_passes_bits() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        // Positions under, at and past a block (16), channels of the models and odd ones.
        for (n, p, o) in [
            (1, 5, 3),
            (2, 16, 32),
            (3, 33, 64),
            (2, 81, 7),
            (1, 400, 16),
        ] {
            let y0 = random(&mut rng, n * p * o, 1.0);
            let b = random(&mut rng, o, 0.5);
            let (mut y_fast, mut y_ref) = (y0.clone(), y0);
            let (mut out_fast, mut out_ref) = (vec![f32::NAN; n * o * p], vec![0.0; n * o * p]);
            bias_relu_to_planes(&mut y_fast, &b, n, p, &mut out_fast);
            planes_by_element(&mut y_ref, &b, n, p, &mut out_ref);
            assert_eq!(y_fast, y_ref, "relu rows {n}x{p}x{o}");
            assert_eq!(out_fast, out_ref, "planes {n}x{p}x{o}");
            let g = random(&mut rng, n * o * p, 1.0);
            let (mut dz_fast, mut dz_ref) = (vec![f32::NAN; n * p * o], vec![0.0; n * p * o]);
            let (mut db_fast, mut db_ref) = (vec![0.0; o], vec![0.0; o]);
            masked_rows_from_planes(&g, &y_fast, n, p, &mut dz_fast, &mut db_fast);
            rows_by_element(&g, &y_ref, n, p, &mut dz_ref, &mut db_ref);
            assert_eq!(dz_fast, dz_ref, "masked rows {n}x{p}x{o}");
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&db_fast), bits(&db_ref), "bias sums {n}x{p}x{o}");
        }
    }

    #[test]
    fn col2im_of_every_fixed_width_matches_the_general_one() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(12);
        for (kernel, stride) in [([3, 3], [1, 1]), ([4, 4], [2, 2]), ([8, 8], [4, 4])] {
            let d = ConvDims {
                n: 2,
                c: 3,
                h: 21,
                w: 19,
                o: 1,
                kernel,
                stride,
            };
            let cols = random(&mut rng, d.rows() * d.patch(), 1.0);
            let (mut fixed, mut general) = (vec![1.0; 2 * 3 * 21 * 19], vec![2.0; 2 * 3 * 21 * 19]);
            col2im_into(&cols, &d, 2, &mut fixed);
            col2im_rows::<0>(&cols, &d, 2, &mut general);
            assert_eq!(fixed, general, "kernel {kernel:?}");
        }
    }

    #[test]
    fn the_first_layer_on_host_images_matches_burns_too() {
        let device = Device::flex().autodiff();
        let shape = [4, 3, 13, 13];
        let conv = layer(3, 8, [6, 6], [3, 3], 5);
        let pixels: Vec<u8> = (0..shape.iter().product::<usize>())
            .map(|i| (i * 37 % 256) as u8)
            .collect();
        let floats: Vec<f32> = pixels.iter().map(|&p| f32::from(p) / 255.0).collect();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(6);
        let weights = random(&mut rng, 4 * 8 * 3 * 3, 1.0);
        let loss = |y: Tensor<4>| {
            y.mul(Tensor::from_data(
                TensorData::new(weights.clone(), [4, 8, 3, 3]),
                &device,
            ))
            .sum()
        };
        let reference = {
            let x = Tensor::<4>::from_data(TensorData::new(floats.clone(), shape), &device);
            let y = relu(conv.forward(x));
            let g = loss(y.clone()).backward();
            [
                host(y),
                host(conv.weight.val().grad(&g).unwrap()),
                host(conv.bias.as_ref().unwrap().val().grad(&g).unwrap()),
            ]
        };
        for images in [Frames::U8(&pixels), Frames::F32(&floats)] {
            let y = conv_relu_host(&conv, images, shape).unwrap();
            let g = loss(y.clone()).backward();
            let fused = [
                host(y),
                host(conv.weight.val().grad(&g).unwrap()),
                host(conv.bias.as_ref().unwrap().val().grad(&g).unwrap()),
            ];
            for (what, (a, b)) in ["y", "grad w", "grad b"]
                .iter()
                .zip(fused.iter().zip(&reference))
            {
                assert_close(what, a, b, 1e-5);
            }
        }
    }

    #[test]
    fn the_backward_matches_central_finite_differences() {
        let d = ConvDims {
            n: 2,
            c: 2,
            h: 5,
            w: 6,
            o: 3,
            kernel: [3, 2],
            stride: [2, 2],
        };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let x = random(&mut rng, 2 * 2 * 5 * 6, 1.0);
        let w = random(&mut rng, 3 * 2 * 3 * 2, 1.0);
        let b = random(&mut rng, 3, 0.2);
        let weights = random(&mut rng, d.rows() * d.o, 1.0);
        let loss = |x: &[f32], w: &[f32], b: &[f32]| -> f64 {
            let (out, _) = forward(&d, Frames::F32(x), w, b);
            out.iter()
                .zip(&weights)
                .map(|(a, c)| f64::from(*a) * f64::from(*c))
                .sum()
        };
        let (_, tape) = forward(&d, Frames::F32(&x), &w, &b);
        let g = backward(&d, &tape, &weights, Some(&w));
        let eps = 1e-3f32;
        let check = |what: &str, analytic: &[f32], which: usize| {
            for i in 0..analytic.len() {
                let mut args = [x.clone(), w.clone(), b.clone()];
                args[which][i] += eps;
                let up = loss(&args[0], &args[1], &args[2]);
                args[which][i] -= 2.0 * eps;
                let down = loss(&args[0], &args[1], &args[2]);
                let numeric = (up - down) / (2.0 * f64::from(eps));
                let a = f64::from(analytic[i]);
                // A ReLU kink within eps of a pre-activation breaks the difference: rare,
                // and visible as a large mismatch on that one entry.
                assert!(
                    (a - numeric).abs() <= 2e-3 * (1.0 + numeric.abs()),
                    "{what}[{i}]: analytic {a} vs finite difference {numeric}"
                );
            }
        };
        check("x", g.x.as_ref().unwrap(), 0);
        check("w", &g.w, 1);
        check("b", &g.b, 2);
    }

    #[test]
    fn one_thread_and_two_give_the_same_bits() {
        // The halves are fixed by the batch, not by the pool, so a machine with one core
        // trains exactly as one with two.
        let d = ConvDims {
            n: 41,
            c: 3,
            h: 40,
            w: 40,
            o: 64,
            kernel: [6, 6],
            stride: [3, 3],
        };
        // Large enough for the two halves to run on two threads.
        assert!(d.rows() * d.patch() * d.o >= PARALLEL_MACS);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        let x = random(&mut rng, 41 * 3 * 40 * 40, 1.0);
        let w = random(&mut rng, 64 * 3 * 36, 1.0);
        let b = random(&mut rng, 64, 0.2);
        let g = random(&mut rng, d.rows() * d.o, 1.0);
        let run = || {
            let (out, tape) = forward(&d, Frames::F32(&x), &w, &b);
            let grads = backward(&d, &tape, &g, Some(&w));
            (out, grads.w, grads.b, grads.x.unwrap())
        };
        let two = run();
        SEQUENTIAL.store(true, std::sync::atomic::Ordering::Relaxed);
        let one = run();
        SEQUENTIAL.store(false, std::sync::atomic::Ordering::Relaxed);
        assert_eq!(one, two);
    }

    #[test]
    fn padded_grouped_or_unbiased_layers_take_the_plain_path() {
        let device = Device::flex().autodiff();
        let x = Tensor::<4>::zeros([1, 2, 6, 6], &device);
        let padded = burn::nn::conv::Conv2dConfig::new([2, 2], [3, 3])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .init(&device);
        assert!(conv_relu(&padded, &x).is_none());
        let grouped = burn::nn::conv::Conv2dConfig::new([2, 2], [3, 3])
            .with_groups(2)
            .init(&device);
        assert!(conv_relu(&grouped, &x).is_none());
        let unbiased = burn::nn::conv::Conv2dConfig::new([2, 2], [3, 3])
            .with_bias(false)
            .init(&device);
        assert!(conv_relu(&unbiased, &x).is_none());
    }
}
