//! ResNet18 (He et al. 2016) as torchvision builds it, returning the four stage outputs.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

use sp_weights::{KeyMap, WeightError, WeightSource, load_pytorch_weights};

use crate::conv_grad::conv2d;
use crate::{Norm2d, NormKind, fold_batch_norm};

/// torchvision's `resnet18` state dict onto our paths: `downsample.0` / `.1` are our
/// `downsample.conv` / `.norm`; the ImageNet classifier `fc` and BatchNorm's
/// `num_batches_tracked` are not used.
const TORCHVISION_KEYS: KeyMap<'static> = KeyMap {
    rules: &[
        (r"\.downsample\.0\.", ".downsample.conv."),
        (r"\.downsample\.1\.", ".downsample.norm."),
    ],
    ignored: &[r"^fc\.(weight|bias)$", r"\.num_batches_tracked$"],
    ..KeyMap::IDENTITY
};

fn conv(c_in: usize, c_out: usize, kernel: usize, stride: usize, padding: usize, device: &Device) -> Conv2d {
    Conv2dConfig::new([c_in, c_out], [kernel, kernel])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(padding, padding, padding, padding))
        .with_bias(false)
        .init(device)
}

/// 1x1 strided conv + norm on the identity path when the shape changes.
#[derive(Module, Debug)]
pub struct Downsample {
    pub conv: Conv2d,
    pub norm: Norm2d,
}

/// conv3x3 - norm - ReLU - conv3x3 - norm, + identity, ReLU.
#[derive(Module, Debug)]
pub struct BasicBlock {
    pub conv1: Conv2d,
    pub bn1: Norm2d,
    pub conv2: Conv2d,
    pub bn2: Norm2d,
    pub downsample: Option<Downsample>,
}

impl BasicBlock {
    fn new(c_in: usize, c_out: usize, stride: usize, norm: NormKind, device: &Device) -> Self {
        Self {
            conv1: conv(c_in, c_out, 3, stride, 1, device),
            bn1: Norm2d::new(norm, c_out, device),
            conv2: conv(c_out, c_out, 3, 1, 1, device),
            bn2: Norm2d::new(norm, c_out, device),
            downsample: (stride != 1 || c_in != c_out).then(|| Downsample {
                conv: conv(c_in, c_out, 1, stride, 0, device),
                norm: Norm2d::new(norm, c_out, device),
            }),
        }
    }

    /// Each frozen BatchNorm folded into its convolution ([`fold_batch_norm`]).
    fn fold_batch_norm(self) -> Self {
        let (conv1, bn1) = fold_batch_norm(self.conv1, self.bn1);
        let (conv2, bn2) = fold_batch_norm(self.conv2, self.bn2);
        let downsample = self.downsample.map(|d| {
            let (conv, norm) = fold_batch_norm(d.conv, d.norm);
            Downsample { conv, norm }
        });
        Self {
            conv1,
            bn1,
            conv2,
            bn2,
            downsample,
        }
    }

    /// (B, C_in, H, W) -> (B, C_out, H/s, W/s)
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let out = relu(self.bn1.forward(conv2d(&self.conv1, x.clone())));
        let out = self.bn2.forward(conv2d(&self.conv2, out));
        let identity = match &self.downsample {
            Some(d) => d.norm.forward(conv2d(&d.conv, x)),
            None => x,
        };
        relu(out + identity)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ResNet18Config {
    pub norm: NormKind,
    /// Channels of the stem and the first stage: 64 is torchvision's ResNet18; smaller widths
    /// (multiples of 16, for GroupNorm's C/16 groups) make CPU-sized variants.
    pub base_width: usize,
}

impl ResNet18Config {
    /// torchvision's ResNet18 with the given normalisation.
    pub fn standard(norm: NormKind) -> Self {
        Self { norm, base_width: 64 }
    }

    /// Widths of C2..C5: base x [1, 2, 4, 8].
    pub fn stage_channels(&self) -> [usize; 4] {
        [1, 2, 4, 8].map(|m| m * self.base_width)
    }

    pub fn init(&self, device: &Device) -> ResNet18 {
        let widths = self.stage_channels();
        let base = self.base_width;
        let mut c_in = base;
        let mut stage = |i: usize| {
            let c = widths[i];
            let stride = if i == 0 { 1 } else { 2 };
            let blocks = vec![
                BasicBlock::new(c_in, c, stride, self.norm, device),
                BasicBlock::new(c, c, 1, self.norm, device),
            ];
            c_in = c;
            blocks
        };
        let (layer1, layer2, layer3, layer4) = (stage(0), stage(1), stage(2), stage(3));
        ResNet18 {
            conv1: conv(3, base, 7, 2, 3, device),
            bn1: Norm2d::new(self.norm, base, device),
            maxpool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            layer1,
            layer2,
            layer3,
            layer4,
        }
    }
}

#[derive(Module, Debug)]
pub struct ResNet18 {
    pub conv1: Conv2d,
    pub bn1: Norm2d,
    pub maxpool: MaxPool2d,
    pub layer1: Vec<BasicBlock>,
    pub layer2: Vec<BasicBlock>,
    pub layer3: Vec<BasicBlock>,
    pub layer4: Vec<BasicBlock>,
}

impl ResNet18 {
    /// Loads torchvision's `resnet18` weights (a local safetensors file of its state dict) into
    /// a network built with frozen BatchNorm and the standard width; every key is checked.
    pub fn load_torchvision_weights(self, source: WeightSource) -> Result<Self, WeightError> {
        let frozen = matches!(self.bn1, Norm2d::FrozenBatch(_));
        let width = self.conv1.weight.dims()[0];
        if !frozen || width != 64 {
            return Err(WeightError {
                origin: source.origin(),
                reason: format!(
                    "torchvision's ResNet18 weights need the standard network with frozen BatchNorm \
                     (`norm = \"frozen-batch\"`, `base_width = 64`); this one has {} and width {width}",
                    if frozen { "frozen BatchNorm" } else { "GroupNorm" }
                ),
            });
        }
        load_pytorch_weights(self, source, TORCHVISION_KEYS)
    }

    /// For inference: each frozen BatchNorm folded into the convolution before it, one
    /// elementwise pass fewer per norm (the same function up to float rounding); a GroupNorm
    /// network is returned as it is.
    pub fn fold_batch_norm(self) -> Self {
        let (conv1, bn1) = fold_batch_norm(self.conv1, self.bn1);
        let fold = |blocks: Vec<BasicBlock>| blocks.into_iter().map(BasicBlock::fold_batch_norm).collect();
        Self {
            conv1,
            bn1,
            maxpool: self.maxpool,
            layer1: fold(self.layer1),
            layer2: fold(self.layer2),
            layer3: fold(self.layer3),
            layer4: fold(self.layer4),
        }
    }

    /// image (B, 3, H, W) -> [C2 (B, w, H/4, W/4), C3 (B, 2w, H/8), C4 (B, 4w, H/16), C5 (B, 8w, H/32)],
    /// w = base width (64 for the standard network)
    pub fn forward(&self, image: Tensor<4>) -> [Tensor<4>; 4] {
        let mut x = self
            .maxpool
            .forward(relu(self.bn1.forward(conv2d(&self.conv1, image))));
        let mut run = |blocks: &[BasicBlock]| {
            x = blocks.iter().fold(x.clone(), |x, b| b.forward(x));
            x.clone()
        };
        [
            run(&self.layer1),
            run(&self.layer2),
            run(&self.layer3),
            run(&self.layer4),
        ]
    }
}
