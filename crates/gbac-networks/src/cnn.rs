//! Convolutional encoders: the glimpse network's CNN (layout chosen by glimpse size, spec §3)
//! and the baselines' frame CNNs (Nature-DQN at 84x84, the paper's full-frame CNN at 210x160).
//!
//! Every CNN here is valid-padded convolutions with ReLU, flattened, then one linear layer
//! with ReLU to `d_output` features.

use burn::config::Config;
use burn::module::Module;
use burn::nn::Linear;
use burn::nn::conv::Conv2d;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use gbac_glimpse::{FrameShape, RetinaConfig};
use rand::Rng;

use crate::NetworkError;
use crate::frames::Frames;
use crate::im2col::im2col;
use crate::init::{RELU_GAIN, conv2d, linear};

/// One convolution: output channels, kernel and stride (`[height, width]`).
#[derive(Config, Debug, PartialEq, Eq)]
pub struct ConvLayer {
    /// Output channels.
    pub channels: usize,
    /// Kernel size `[kh, kw]`.
    pub kernel: [usize; 2],
    /// Stride `[sh, sw]`.
    pub stride: [usize; 2],
}

impl ConvLayer {
    /// A square layer: `channels`, kernel `k x k`, stride `s`.
    pub fn square(channels: usize, kernel: usize, stride: usize) -> Self {
        Self::new(channels, [kernel, kernel], [stride, stride])
    }
}

/// The glimpse CNN's layers for glimpse size `g` (spec §3 table): 1 layer of 64 channels,
/// 2 layers of 32, 64 or 3 layers of 32, 64, 64.
///
/// ```
/// use gbac_networks::cnn::{glimpse_conv_layout, ConvLayer};
///
/// assert_eq!(glimpse_conv_layout(40), vec![ConvLayer::square(32, 6, 3), ConvLayer::square(64, 4, 2)]);
/// assert_eq!(glimpse_conv_layout(12), vec![ConvLayer::square(64, 4, 2)]);
/// ```
pub fn glimpse_conv_layout(g: usize) -> Vec<ConvLayer> {
    let ks: &[(usize, usize)] = match g {
        0..=15 => &[(4, 2)],
        16..=25 => &[(6, 4)],
        26..=35 => &[(5, 2), (4, 2)],
        36..=55 => &[(6, 3), (4, 2)],
        56..=65 => &[(8, 4), (4, 2)],
        66..=75 => &[(8, 4), (6, 2)],
        76..=85 => &[(8, 4), (4, 2), (4, 1)],
        86..=96 => &[(8, 4), (4, 2), (3, 1)],
        97..=105 => &[(10, 5), (4, 2), (2, 1)],
        106..=125 => &[(10, 5), (4, 2), (3, 1)],
        126..=135 => &[(10, 5), (6, 2), (3, 1)],
        136..=145 => &[(8, 4), (6, 3), (3, 1)],
        _ => &[(8, 4), (6, 3), (4, 1)],
    };
    let channels: &[usize] = match ks.len() {
        1 => &[64],
        2 => &[32, 64],
        _ => &[32, 64, 64],
    };
    ks.iter()
        .zip(channels)
        .map(|(&(k, s), &c)| ConvLayer::square(c, k, s))
        .collect()
}

/// Nature-DQN's layers, for 84x84 frames: (32, 8, 4), (64, 4, 2), (64, 3, 1).
pub fn nature_conv_layout() -> Vec<ConvLayer> {
    vec![
        ConvLayer::square(32, 8, 4),
        ConvLayer::square(64, 4, 2),
        ConvLayer::square(64, 3, 1),
    ]
}

/// The paper's full-frame layers, for 210x160 frames: (32, 15, 5), (64, 5, stride (4, 3)),
/// (64, 3, 1); like Nature-DQN at 84x84 they end at 7x7x64.
pub fn full_frame_conv_layout() -> Vec<ConvLayer> {
    vec![
        ConvLayer::square(32, 15, 5),
        ConvLayer::new(64, [5, 5], [4, 3]),
        ConvLayer::square(64, 3, 1),
    ]
}

/// The frame CNN a baseline uses on a `height x width` frame: the paper's full-frame layout
/// on Atari-sized frames (at least 150 rows, e.g. 210x160), Nature-DQN otherwise (84x84,
/// CarRacing's 96x96).
///
/// ```
/// use gbac_networks::cnn::{frame_conv_layout, full_frame_conv_layout, nature_conv_layout};
///
/// assert_eq!(frame_conv_layout(210, 160), full_frame_conv_layout());
/// assert_eq!(frame_conv_layout(84, 84), nature_conv_layout());
/// ```
pub fn frame_conv_layout(height: usize, width: usize) -> Vec<ConvLayer> {
    if height >= 150 && conv_output_hw(&full_frame_conv_layout(), height, width).is_some() {
        full_frame_conv_layout()
    } else {
        nature_conv_layout()
    }
}

/// The small frame layers the native tasks' baselines use (48x32 Catch and the like):
/// (16, 4, 2), (32, 3, 2).
pub fn small_frame_conv_layout() -> Vec<ConvLayer> {
    vec![ConvLayer::square(16, 4, 2), ConvLayer::square(32, 3, 2)]
}

/// Spatial output `[h, w]` of valid-padded `layers` on an `height x width` input, or `None`
/// when some layer's kernel does not fit its input.
pub fn conv_output_hw(layers: &[ConvLayer], height: usize, width: usize) -> Option<[usize; 2]> {
    let mut hw = [height, width];
    for layer in layers {
        for (a, side) in hw.iter_mut().enumerate() {
            if layer.kernel[a] > *side || layer.stride[a] == 0 {
                return None;
            }
            *side = (*side - layer.kernel[a]) / layer.stride[a] + 1;
        }
    }
    Some(hw)
}

/// Configuration of a [`Cnn`]: input `[channels, height, width]`, conv layers, FC size.
///
/// ```
/// use gbac_networks::cnn::{CnnConfig, nature_conv_layout};
///
/// let config = CnnConfig::new(4, 84, 84, nature_conv_layout(), 512);
/// assert_eq!(config.flat_features().unwrap(), 3136);
/// ```
#[derive(Config, Debug)]
pub struct CnnConfig {
    /// Input channels.
    pub in_channels: usize,
    /// Input height.
    pub height: usize,
    /// Input width.
    pub width: usize,
    /// Convolutions, in order.
    pub layers: Vec<ConvLayer>,
    /// Features out of the final linear layer.
    pub d_output: usize,
}

impl CnnConfig {
    /// The glimpse CNN GBAC and PPO Random share: the `P * C` stacked patches of a glimpse,
    /// `g x g`, through [`glimpse_conv_layout`]`(g)` to `h_g` features.
    ///
    /// ```
    /// use gbac_glimpse::RetinaConfig;
    /// use gbac_networks::cnn::CnnConfig;
    ///
    /// let config = CnnConfig::glimpse(&RetinaConfig::new(40, 3), 1, 384);
    /// assert_eq!((config.in_channels, config.height, config.d_output), (3, 40, 384));
    /// ```
    pub fn glimpse(retina: &RetinaConfig, frame_channels: usize, h_g: usize) -> Self {
        let g = retina.glimpse_size;
        Self::new(
            retina.num_patches * frame_channels,
            g,
            g,
            glimpse_conv_layout(g),
            h_g,
        )
    }

    /// A baseline's frame CNN: `layers`, or [`frame_conv_layout`]'s for the frame's size.
    ///
    /// ```
    /// use gbac_networks::cnn::{CnnConfig, nature_conv_layout};
    /// use gbac_spaces::FrameShape;
    ///
    /// let config = CnnConfig::frame(FrameShape::new(4, 84, 84), None, 512);
    /// assert_eq!(config.layers, nature_conv_layout());
    /// ```
    pub fn frame(frame: FrameShape, layers: Option<&[ConvLayer]>, hidden: usize) -> Self {
        let layers = layers.map_or_else(
            || frame_conv_layout(frame.height, frame.width),
            <[ConvLayer]>::to_vec,
        );
        Self::new(frame.channels, frame.height, frame.width, layers, hidden)
    }

    /// Features entering the linear layer (`channels * h * w` of the last conv).
    pub fn flat_features(&self) -> Result<usize, NetworkError> {
        let [h, w] = conv_output_hw(&self.layers, self.height, self.width).ok_or_else(|| {
            NetworkError::ConvDoesNotFit {
                height: self.height,
                width: self.width,
                layers: format!(
                    "{:?}",
                    self.layers
                        .iter()
                        .map(|l| (l.kernel, l.stride))
                        .collect::<Vec<_>>()
                ),
            }
        })?;
        let c = self.layers.last().map_or(self.in_channels, |l| l.channels);
        Ok(c * h * w)
    }

    /// Build with orthogonal weights (gain `sqrt(2)`) and zero biases, drawing from `rng`.
    pub fn init_with_rng<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        device: &Device,
    ) -> Result<Cnn, NetworkError> {
        let flat = self.flat_features()?;
        let mut convs = Vec::with_capacity(self.layers.len());
        let mut c_in = self.in_channels;
        for layer in &self.layers {
            convs.push(conv2d(
                [c_in, layer.channels],
                layer.kernel,
                layer.stride,
                RELU_GAIN,
                rng,
                device,
            ));
            c_in = layer.channels;
        }
        Ok(Cnn {
            convs,
            fc: linear(flat, self.d_output, RELU_GAIN, rng, device),
        })
    }

    /// Build from a fixed seed (see [`init_with_rng`](Self::init_with_rng)).
    pub fn init(&self, device: &Device) -> Result<Cnn, NetworkError> {
        self.init_with_rng(&mut crate::default_init_rng(), device)
    }

    /// Output shape of each layer, `[channels, h, w]` (convs) then `[d_output]`, for summaries.
    pub fn layer_shapes(&self) -> Vec<Vec<usize>> {
        let mut shapes = Vec::new();
        let mut hw = [self.height, self.width];
        for layer in &self.layers {
            for (a, side) in hw.iter_mut().enumerate() {
                *side = side.saturating_sub(layer.kernel[a]) / layer.stride[a].max(1) + 1;
            }
            shapes.push(vec![layer.channels, hw[0], hw[1]]);
        }
        shapes.push(vec![self.d_output]);
        shapes
    }
}

/// Convolutions with ReLU, flatten, linear with ReLU.
#[derive(Module, Debug)]
pub struct Cnn {
    /// The convolutions, in order.
    pub convs: Vec<Conv2d>,
    /// The final linear layer.
    pub fc: Linear,
}

/// `relu(conv.forward(x))`, fused on burn-flex.
fn conv_relu(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    #[cfg(feature = "flex")]
    if let Some(y) = crate::fused::conv::conv_relu(conv, &x) {
        return y;
    }
    relu(conv.forward(x))
}

/// The first layer on host images through burn ops: one matmul over the host patches.
fn first_layer_reference(
    first: &Conv2d,
    images: Frames<'_>,
    shape: [usize; 4],
    device: &Device,
) -> Tensor<4> {
    let [out_c, in_c, kh, kw] = first.weight.dims();
    let (patches, [oh, ow]) = im2col(images, shape, [kh, kw], first.stride);
    let n = shape[0];
    let patches = Tensor::<2>::from_data(
        TensorData::new(patches, [n * oh * ow, in_c * kh * kw]),
        device,
    );
    let weight = first
        .weight
        .val()
        .reshape([out_c, in_c * kh * kw])
        .transpose();
    let mut y = patches.matmul(weight);
    if let Some(b) = &first.bias {
        y = y.add(b.val().reshape([1, out_c]));
    }
    relu(y).reshape([n, oh, ow, out_c]).permute([0, 3, 1, 2])
}

impl Cnn {
    /// Encode a batch.
    ///
    /// On burn-flex each convolution (with its bias and ReLU) runs as one fused operation
    /// with its own backward ([`crate::fused`]); elsewhere, or with fused ops off, this is
    /// [`forward_reference`](Self::forward_reference).
    ///
    /// # Shapes
    /// `[N, C, H, W] -> [N, d_output]`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let mut x = x;
        for conv in &self.convs {
            x = conv_relu(conv, x);
        }
        self.head(x)
    }

    /// [`forward`](Self::forward) through burn's own convolution: the reference the fused
    /// path is tested against.
    pub fn forward_reference(&self, x: Tensor<4>) -> Tensor<2> {
        let mut x = x;
        for conv in &self.convs {
            x = relu(conv.forward(x));
        }
        self.head(x)
    }

    /// Encode a batch of host images `[N, C, H, W]` (`shape`), on `device`.
    ///
    /// Same result as [`forward`](Self::forward) on the same values; faster, because the first
    /// convolution, whose input needs no gradient, reads patches gathered on the host and
    /// skips its input's gradient. On burn-flex every layer is fused (see `forward`);
    /// elsewhere the first layer is one burn matmul over the host patches.
    ///
    /// # Panics
    /// If `images` does not hold `shape`'s values.
    pub fn forward_host(
        &self,
        images: Frames<'_>,
        shape: [usize; 4],
        device: &Device,
    ) -> Tensor<2> {
        self.host(images, shape, device, true)
    }

    /// [`forward_host`](Self::forward_host) through plain burn ops only (the first layer as
    /// one burn matmul over host patches, the others burn's convolution): the reference.
    ///
    /// # Panics
    /// If `images` does not hold `shape`'s values.
    pub fn forward_host_reference(
        &self,
        images: Frames<'_>,
        shape: [usize; 4],
        device: &Device,
    ) -> Tensor<2> {
        self.host(images, shape, device, false)
    }

    fn host(
        &self,
        images: Frames<'_>,
        shape: [usize; 4],
        device: &Device,
        fused: bool,
    ) -> Tensor<2> {
        assert_eq!(
            images.len(),
            shape.iter().product::<usize>(),
            "host images do not match {shape:?}"
        );
        let Some((first, rest)) = self.convs.split_first() else {
            let values = match images {
                Frames::U8(v) => v.iter().map(|&p| f32::from(p) * (1.0 / 255.0)).collect(),
                Frames::F32(v) => v.to_vec(),
            };
            return self.head(Tensor::from_data(TensorData::new(values, shape), device));
        };
        #[cfg(feature = "flex")]
        let fast = if fused {
            crate::fused::conv::conv_relu_host(first, images, shape)
        } else {
            None
        };
        #[cfg(not(feature = "flex"))]
        let fast = None;
        let mut x = match fast {
            Some(x) => x,
            None => first_layer_reference(first, images, shape, device),
        };
        for conv in rest {
            x = if fused {
                conv_relu(conv, x)
            } else {
                relu(conv.forward(x))
            };
        }
        self.head(x)
    }

    fn head(&self, x: Tensor<4>) -> Tensor<2> {
        let [n, c, h, w] = x.dims();
        relu(self.fc.forward(x.reshape([n, c * h * w])))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_glimpse_size_of_the_table_gives_a_positive_output() {
        for g in 8..=160 {
            let layers = glimpse_conv_layout(g);
            let hw = conv_output_hw(&layers, g, g);
            assert!(
                hw.is_some_and(|[h, w]| h > 0 && w > 0),
                "g = {g}: {layers:?}"
            );
        }
    }

    #[test]
    fn table_boundaries() {
        assert_eq!(glimpse_conv_layout(15).len(), 1);
        assert_eq!(glimpse_conv_layout(16), vec![ConvLayer::square(64, 6, 4)]);
        assert_eq!(glimpse_conv_layout(96)[2], ConvLayer::square(64, 3, 1));
        assert_eq!(glimpse_conv_layout(146)[2], ConvLayer::square(64, 4, 1));
    }

    #[test]
    fn both_frame_cnns_end_at_7x7() {
        assert_eq!(conv_output_hw(&nature_conv_layout(), 84, 84), Some([7, 7]));
        assert_eq!(
            conv_output_hw(&full_frame_conv_layout(), 210, 160),
            Some([7, 7])
        );
        assert_eq!(frame_conv_layout(210, 160), full_frame_conv_layout());
        assert_eq!(frame_conv_layout(84, 84), nature_conv_layout());
    }

    #[test]
    fn the_host_path_equals_burns_convolution() {
        let device = Device::flex();
        for (layers, shape) in [
            (glimpse_conv_layout(40), [3usize, 6, 40, 40]),
            (full_frame_conv_layout(), [2, 1, 210, 160]),
            (vec![ConvLayer::new(8, [3, 5], [2, 3])], [2, 2, 11, 17]),
        ] {
            let config = CnnConfig::new(shape[1], shape[2], shape[3], layers, 16);
            let cnn = config.init(&device).unwrap();
            let pixels: Vec<u8> = (0..shape.iter().product::<usize>())
                .map(|i| (i * 37 % 256) as u8)
                .collect();
            let floats: Vec<f32> = pixels.iter().map(|&p| f32::from(p) / 255.0).collect();
            let want: Vec<f32> = cnn
                .forward_reference(Tensor::from_data(
                    TensorData::new(floats.clone(), shape),
                    &device,
                ))
                .into_data()
                .try_into_vec()
                .unwrap();
            for images in [Frames::U8(&pixels), Frames::F32(&floats)] {
                let got: Vec<f32> = cnn
                    .forward_host(images, shape, &device)
                    .into_data()
                    .try_into_vec()
                    .unwrap();
                for (a, b) in got.iter().zip(&want) {
                    assert!((a - b).abs() <= 1e-4 * b.abs().max(1.0), "{a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn a_kernel_larger_than_its_input_is_an_error() {
        let config = CnnConfig::new(1, 10, 10, nature_conv_layout(), 16);
        let err = config.flat_features().unwrap_err().to_string();
        assert!(err.contains("10x10"), "{err}");
    }
}
