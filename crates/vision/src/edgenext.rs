//! EdgeNeXt (Maaz et al. 2022) as timm builds it (`timm.models.edgenext`), returning the four
//! stage outputs (strides 4, 8, 16, 32), the CNN stages a feature pyramid reads. The paper's
//! backbone ablation (fig. 7) compares EdgeNeXt-S with ResNet18 as the stereo encoder's 2D
//! encoder.
//!
//! - stem: a 4x4/4 convolution and a channels LayerNorm;
//! - four stages (stage 0 keeps the stem's stride; the others begin with a LayerNorm and a 2x2/2
//!   convolution), each of `ConvBlock`s (a depthwise k x k convolution, LayerNorm, an MLP of 4x
//!   width with GELU, a layer scale, the residual) and, last, `global_blocks` split depthwise
//!   transposed attention blocks (SDTA: the channels split in `scales` groups, each but the last
//!   a depthwise 3x3 convolution of itself plus the previous group's output (Res2Net); an
//!   optional Fourier position encoding; cross-covariance attention over channels (XCA: a C/h x
//!   C/h attention of L2-normalised queries and keys, a learnt temperature per head); then the
//!   LayerNorm, MLP and layer scale of a ConvBlock).
//!
//! Field names are timm's, so its state dicts load with few remappings (LayerNorm's weight and
//! bias are burn's gamma and beta; Linear weights transposed).

use burn::module::Param;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{gelu, softmax};
use serde::{Deserialize, Serialize};

use sp_weights::{KeyMap, WeightError, WeightSource, load_pytorch_weights};

/// timm's EdgeNeXt hyper-parameters.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EdgeNextConfig {
    pub dims: [usize; 4],
    pub depths: [usize; 4],
    /// SDTA blocks at the end of each stage.
    pub global_blocks: [usize; 4],
    pub kernel_sizes: [usize; 4],
    pub heads: [usize; 4],
    /// Channel groups of each stage's SDTA blocks.
    pub scales: [usize; 4],
    /// Whether each stage's SDTA blocks add the Fourier position encoding.
    pub position_encoding: [bool; 4],
    pub expand_ratio: usize,
}

impl EdgeNextConfig {
    /// `edgenext_small` (5.6M parameters, 79.4% ImageNet top-1).
    pub fn small() -> Self {
        Self {
            dims: [48, 96, 160, 304],
            depths: [3, 3, 9, 3],
            global_blocks: [0, 1, 1, 1],
            kernel_sizes: [3, 5, 7, 9],
            heads: [8; 4],
            scales: [2, 2, 3, 4],
            position_encoding: [false, true, false, false],
            expand_ratio: 4,
        }
    }

    /// Channels of the four stage outputs (C2..C5).
    pub fn stage_channels(&self) -> [usize; 4] {
        self.dims
    }

    /// Side of stage `i`'s output (C2..C5 as 0..4) for an input side `side`: the 4x4/4 stem and
    /// each 2x2/2 downsampling floor, unpadded as timm's.
    pub fn stage_side(side: usize, stage: usize) -> usize {
        (side / 4) >> stage
    }

    pub fn init(&self, device: &Device) -> EdgeNext {
        let stages = (0..4)
            .map(|i| {
                let (c_in, c) = (if i == 0 { self.dims[0] } else { self.dims[i - 1] }, self.dims[i]);
                let downsample = (i > 0).then(|| StageDownsample {
                    norm: LayerNorm2d::new(c_in, device),
                    conv: conv(c_in, c, 2, 2, 0, 1, device),
                });
                let blocks = (0..self.depths[i])
                    .map(|j| {
                        if j < self.depths[i] - self.global_blocks[i] {
                            Block::Conv(ConvBlock::new(c, self.kernel_sizes[i], self.expand_ratio, device))
                        } else {
                            Block::Sdta(SdtaBlock::new(
                                c,
                                self.scales[i],
                                self.heads[i],
                                self.position_encoding[i],
                                self.expand_ratio,
                                device,
                            ))
                        }
                    })
                    .collect();
                Stage { downsample, blocks }
            })
            .collect();
        EdgeNext {
            stem_conv: conv(3, self.dims[0], 4, 4, 0, 1, device),
            stem_norm: LayerNorm2d::new(self.dims[0], device),
            stages,
        }
    }
}

/// A k x k convolution with bias (`groups` = channels: depthwise).
fn conv(
    c_in: usize,
    c_out: usize,
    kernel: usize,
    stride: usize,
    padding: usize,
    groups: usize,
    device: &Device,
) -> Conv2d {
    Conv2dConfig::new([c_in, c_out], [kernel, kernel])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(padding, padding, padding, padding))
        .with_groups(groups)
        .init(device)
}

fn layer_norm(channels: usize, device: &Device) -> LayerNorm {
    LayerNormConfig::new(channels).with_epsilon(1e-6).init(device)
}

/// A layer scale, initialised as timm does (1e-6).
fn layer_scale(channels: usize, device: &Device) -> Param<Tensor<1>> {
    Param::from_tensor(Tensor::full([channels], 1e-6, device))
}

/// LayerNorm over the channels of (B, C, H, W) (timm's LayerNorm2d).
#[derive(Module, Debug)]
pub struct LayerNorm2d {
    pub norm: LayerNorm,
}

impl LayerNorm2d {
    fn new(channels: usize, device: &Device) -> Self {
        Self {
            norm: layer_norm(channels, device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.norm.forward(x.permute([0, 2, 3, 1])).permute([0, 3, 1, 2])
    }
}

/// Linear - GELU - Linear on the last axis.
#[derive(Module, Debug)]
pub struct Mlp {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl Mlp {
    fn new(dim: usize, ratio: usize, device: &Device) -> Self {
        Self {
            fc1: LinearConfig::new(dim, ratio * dim).init(device),
            fc2: LinearConfig::new(ratio * dim, dim).init(device),
        }
    }

    fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        self.fc2.forward(gelu(self.fc1.forward(x)))
    }
}

/// The inverted bottleneck both blocks end with: on (B, H, W, C), LayerNorm, MLP, layer scale.
fn bottleneck(norm: &LayerNorm, mlp: &Mlp, gamma: &Param<Tensor<1>>, x: Tensor<4>) -> Tensor<4> {
    let c = gamma.dims()[0];
    mlp.forward(norm.forward(x)) * gamma.val().reshape([1, 1, 1, c])
}

#[derive(Module, Debug)]
pub struct ConvBlock {
    pub conv_dw: Conv2d,
    pub norm: LayerNorm,
    pub mlp: Mlp,
    pub gamma: Param<Tensor<1>>,
}

impl ConvBlock {
    fn new(dim: usize, kernel: usize, ratio: usize, device: &Device) -> Self {
        Self {
            conv_dw: conv(dim, dim, kernel, 1, (kernel - 1) / 2, dim, device),
            norm: layer_norm(dim, device),
            mlp: Mlp::new(dim, ratio, device),
            gamma: layer_scale(dim, device),
        }
    }

    /// (B, C, H, W) -> (B, C, H, W)
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = self.conv_dw.forward(x.clone()).permute([0, 2, 3, 1]);
        x + bottleneck(&self.norm, &self.mlp, &self.gamma, y).permute([0, 3, 1, 2])
    }
}

/// DETR's sine position encoding over the grid, projected to the channels (timm's
/// PositionalEncodingFourier, 32 frequencies per axis).
#[derive(Module, Debug)]
pub struct PositionEncoding {
    pub token_projection: Conv2d,
}

const FOURIER_DIM: usize = 32;

impl PositionEncoding {
    /// (1, C, H, W) for an H x W grid.
    fn forward(&self, [h, w]: [usize; 2], device: &Device) -> Tensor<4> {
        let scale = 2.0 * std::f32::consts::PI;
        let eps = 1e-6f32;
        let d = FOURIER_DIM;
        // Per axis: position p in 1..=n normalised to p / (n + eps) * 2 pi, over temperature
        // 10000^(2 floor(i / 2) / d); even i take sin, odd cos. Channels: y then x.
        let inv: Vec<f32> = (0..d)
            .map(|i| 10000f32.powf(2.0 * (i / 2) as f32 / d as f32))
            .collect();
        let mut data = vec![0.0f32; 2 * d * h * w];
        for y in 0..h {
            for x in 0..w {
                let ey = (y + 1) as f32 / (h as f32 + eps) * scale;
                let ex = (x + 1) as f32 / (w as f32 + eps) * scale;
                for i in 0..d {
                    let (vy, vx) = (ey / inv[i], ex / inv[i]);
                    let (py, px) = if i % 2 == 0 {
                        (vy.sin(), vx.sin())
                    } else {
                        (vy.cos(), vx.cos())
                    };
                    // timm stacks (sin of even, cos of odd) then flattens: channel 2k is sin of
                    // frequency 2k, 2k + 1 cos of frequency 2k + 1.
                    data[(i * h + y) * w + x] = py;
                    data[((d + i) * h + y) * w + x] = px;
                }
            }
        }
        let grid = Tensor::<4>::from_data(TensorData::new(data, [1, 2 * d, h, w]), device);
        self.token_projection.forward(grid)
    }
}

/// Cross-covariance attention over channels.
#[derive(Module, Debug)]
pub struct Xca {
    /// (heads, 1, 1)
    pub temperature: Param<Tensor<3>>,
    pub qkv: Linear,
    pub proj: Linear,
    #[module(skip)]
    heads: usize,
}

impl Xca {
    /// (B, N, C) -> (B, N, C)
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, n, c] = x.dims();
        let (h, d) = (self.heads, c / self.heads);
        // (B, N, 3, h, d) -> (3, B, h, d, N)
        let qkv = self
            .qkv
            .forward(x)
            .reshape([b, n, 3, h, d])
            .permute([2, 0, 3, 4, 1]);
        let part = |i: usize| qkv.clone().narrow(0, i, 1).reshape([b, h, d, n]);
        let normalise = |t: Tensor<4>| {
            let norm = t.clone().powi_scalar(2).sum_dim(3).sqrt().clamp_min(1e-12);
            t / norm
        };
        let (q, k, v) = (normalise(part(0)), normalise(part(1)), part(2));
        let attn = q.matmul(k.swap_dims(2, 3)) * self.temperature.val().reshape([1, h, 1, 1]);
        let out = softmax(attn, 3).matmul(v); // (B, h, d, N)
        self.proj.forward(out.permute([0, 3, 1, 2]).reshape([b, n, c]))
    }
}

/// Split depthwise transposed attention.
#[derive(Module, Debug)]
pub struct SdtaBlock {
    pub convs: Vec<Conv2d>,
    pub pos_embd: Option<PositionEncoding>,
    pub norm_xca: LayerNorm,
    pub gamma_xca: Param<Tensor<1>>,
    pub xca: Xca,
    pub norm: LayerNorm,
    pub mlp: Mlp,
    pub gamma: Param<Tensor<1>>,
    /// Channels per group (torch.chunk's: ceil(C / groups), the last one smaller).
    #[module(skip)]
    width: usize,
}

impl SdtaBlock {
    fn new(dim: usize, scales: usize, heads: usize, position: bool, ratio: usize, device: &Device) -> Self {
        let width = dim.div_ceil(scales);
        let convs = scales.saturating_sub(1).max(1);
        Self {
            convs: (0..convs)
                .map(|_| conv(width, width, 3, 1, 1, width, device))
                .collect(),
            pos_embd: position.then(|| PositionEncoding {
                token_projection: conv(2 * FOURIER_DIM, dim, 1, 1, 0, 1, device),
            }),
            norm_xca: layer_norm(dim, device),
            gamma_xca: layer_scale(dim, device),
            xca: Xca {
                temperature: Param::from_tensor(Tensor::ones([heads, 1, 1], device)),
                qkv: LinearConfig::new(dim, 3 * dim).init(device),
                proj: LinearConfig::new(dim, dim).init(device),
                heads,
            },
            norm: layer_norm(dim, device),
            mlp: Mlp::new(dim, ratio, device),
            gamma: layer_scale(dim, device),
            width,
        }
    }

    /// (B, C, H, W) -> (B, C, H, W)
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let [b, c, h, w] = x.dims();
        let device = x.device();
        // The Res2Net split: group i (but the last) is conv_i(group i + output i-1).
        let groups = self.convs.len() + 1;
        let split: Vec<Tensor<4>> = (0..groups)
            .map(|i| {
                let start = i * self.width;
                x.clone().narrow(1, start, self.width.min(c - start))
            })
            .collect();
        let mut outputs = Vec::with_capacity(groups);
        let mut previous: Option<Tensor<4>> = None;
        for (i, conv) in self.convs.iter().enumerate() {
            let input = match previous.take() {
                Some(p) => p + split[i].clone(),
                None => split[i].clone(),
            };
            let out = conv.forward(input);
            previous = Some(out.clone());
            outputs.push(out);
        }
        outputs.push(split[groups - 1].clone());
        let mixed = Tensor::cat(outputs, 1);
        // XCA over the H*W tokens.
        let mut tokens = mixed.reshape([b, c, h * w]).swap_dims(1, 2);
        if let Some(pos) = &self.pos_embd {
            tokens = tokens
                + pos
                    .forward([h, w], &device)
                    .reshape([1, c, h * w])
                    .swap_dims(1, 2);
        }
        let scaled =
            self.xca.forward(self.norm_xca.forward(tokens.clone())) * self.gamma_xca.val().reshape([1, 1, c]);
        let tokens = tokens + scaled;
        let y = tokens.reshape([b, h, w, c]);
        x + bottleneck(&self.norm, &self.mlp, &self.gamma, y).permute([0, 3, 1, 2])
    }
}

// Eighteen blocks in all; the unboxed variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Block {
    Conv(ConvBlock),
    Sdta(SdtaBlock),
}

impl Block {
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Self::Conv(b) => b.forward(x),
            Self::Sdta(b) => b.forward(x),
        }
    }
}

/// LayerNorm2d then a 2x2/2 convolution.
#[derive(Module, Debug)]
pub struct StageDownsample {
    pub norm: LayerNorm2d,
    pub conv: Conv2d,
}

#[derive(Module, Debug)]
pub struct Stage {
    pub downsample: Option<StageDownsample>,
    pub blocks: Vec<Block>,
}

#[derive(Module, Debug)]
pub struct EdgeNext {
    pub stem_conv: Conv2d,
    pub stem_norm: LayerNorm2d,
    pub stages: Vec<Stage>,
}

/// timm's keys onto ours: `stem.0` / `stem.1` are the stem's convolution and LayerNorm,
/// `downsample.0` / `.1` a stage's LayerNorm and convolution; the classifier head is not used.
const TIMM_KEYS: KeyMap<'static> = KeyMap {
    rules: &[
        (r"^stem\.0\.", "stem_conv."),
        (r"^stem\.1\.", "stem_norm.norm."),
        (r"\.downsample\.0\.", ".downsample.norm.norm."),
        (r"\.downsample\.1\.", ".downsample.conv."),
    ],
    ignored: &[r"^head\.", r"^norm_pre\."],
    ..KeyMap::IDENTITY
};

impl EdgeNext {
    /// Loads timm's `edgenext_small` state dict (a local safetensors file); every key checked.
    pub fn load_timm_weights(self, source: WeightSource) -> Result<Self, WeightError> {
        load_pytorch_weights(self, source, TIMM_KEYS)
    }

    /// Channels of the four stage outputs.
    pub fn stage_channels(&self) -> [usize; 4] {
        std::array::from_fn(|i| {
            let stage = &self.stages[i];
            match stage.blocks.last() {
                Some(Block::Conv(b)) => b.gamma.dims()[0],
                Some(Block::Sdta(b)) => b.gamma.dims()[0],
                None => 0,
            }
        })
    }

    /// image (B, 3, H, W) -> the stage outputs (B, dims[i], H / 4 / 2^i, W / 4 / 2^i), i = 0..4
    pub fn forward(&self, image: Tensor<4>) -> [Tensor<4>; 4] {
        let mut x = self.stem_norm.forward(self.stem_conv.forward(image));
        let mut outputs = Vec::with_capacity(4);
        for stage in &self.stages {
            if let Some(down) = &stage.downsample {
                x = down.conv.forward(down.norm.forward(x));
            }
            x = stage.blocks.iter().fold(x, |x, b| b.forward(x));
            outputs.push(x.clone());
        }
        let [c2, c3, c4, c5]: [Tensor<4>; 4] =
            outputs.try_into().unwrap_or_else(|_| unreachable!("four stages"));
        [c2, c3, c4, c5]
    }
}
