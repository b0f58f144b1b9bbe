//! DINOv2's Vision Transformer (Oquab et al.), as a frozen patch-feature extractor.
//!
//! The architecture and field names are those of the public `dinov2_vits14` checkpoint
//! (`facebookresearch/dinov2`, `DinoVisionTransformer`): a 14x14/14 patch embedding, a CLS token,
//! learned absolute position embeddings for a 37x37 grid (518 px) that are resized bicubically
//! to the input's grid, pre-LN blocks with LayerScale, LayerNorm eps 1e-6. The output is the
//! final-normed patch tokens (`x_norm_patchtokens`) as a feature map.
//!
//! Weights come from a local safetensors conversion of the public checkpoint
//! ([`DinoV2::load_pytorch_weights`]); library code never downloads.

use crate::VisionError;
use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{Gelu, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::softmax;
use serde::{Deserialize, Serialize};
use sp_weights::{KeyMap, WeightError, WeightSource, load_pytorch_weights};

/// ImageNet mean and standard deviation (RGB) that DINOv2 inputs are normalised with.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DinoV2Config {
    pub patch_size: usize,
    /// Token width (384 for ViT-S).
    pub dim: usize,
    pub depth: usize,
    pub heads: usize,
    pub mlp_ratio: usize,
    /// Side of the position-embedding grid stored in the checkpoint (37 = 518 / 14).
    pub position_grid: usize,
    /// Added to the target grid in the resize's scale factor, as the public hub models do (0.1).
    pub interpolate_offset: f64,
}

impl DinoV2Config {
    /// ViT-S/14, the checkpoint `dinov2_vits14` (22M parameters).
    pub fn vit_small() -> Self {
        Self {
            patch_size: 14,
            dim: 384,
            depth: 12,
            heads: 6,
            mlp_ratio: 4,
            position_grid: 37,
            interpolate_offset: 0.1,
        }
    }

    pub fn validate(&self) -> Result<(), VisionError> {
        if self.heads == 0 || !self.dim.is_multiple_of(self.heads) {
            return Err(VisionError::config(
                "dim",
                format!("{} is not divisible by `heads` {}", self.dim, self.heads),
            ));
        }
        for (field, value) in [
            ("patch_size", self.patch_size),
            ("depth", self.depth),
            ("position_grid", self.position_grid),
        ] {
            if value == 0 {
                return Err(VisionError::config(field, "must be at least 1"));
            }
        }
        Ok(())
    }

    /// Random weights (for tests and for shapes; load the checkpoint for features that mean anything).
    pub fn init(&self, device: &Device) -> Result<DinoV2, VisionError> {
        self.validate()?;
        let d = self.dim;
        let p = self.patch_size;
        let normal = |shape: [usize; 3]| {
            Param::from_tensor(Tensor::<3>::random(
                shape,
                burn::tensor::Distribution::Normal(0.0, 0.02),
                device,
            ))
        };
        Ok(DinoV2 {
            patch_embed: PatchEmbed {
                proj: Conv2dConfig::new([3, d], [p, p]).with_stride([p, p]).init(device),
            },
            cls_token: normal([1, 1, d]),
            pos_embed: normal([1, 1 + self.position_grid * self.position_grid, d]),
            blocks: (0..self.depth)
                .map(|_| VitBlock::new(d, self.heads, self.mlp_ratio, device))
                .collect(),
            norm: layer_norm(d, device),
            config: self.clone(),
        })
    }
}

fn layer_norm(dim: usize, device: &Device) -> LayerNorm {
    LayerNormConfig::new(dim).with_epsilon(1e-6).init(device)
}

#[derive(Module, Debug)]
pub struct PatchEmbed {
    pub proj: Conv2d,
}

/// x * gamma per channel (initialised at 1e-5 in training; loaded here).
#[derive(Module, Debug)]
pub struct LayerScale {
    pub gamma: Param<Tensor<1>>,
}

impl LayerScale {
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let d = self.gamma.dims()[0];
        x * self.gamma.val().reshape([1, 1, d])
    }
}

/// Multi-head self-attention with one fused qkv projection (the checkpoint's layout).
#[derive(Module, Debug)]
pub struct VitAttention {
    pub qkv: Linear,
    pub proj: Linear,
    #[module(skip)]
    heads: usize,
}

impl VitAttention {
    /// x (B, N, d) -> (B, N, d)
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, n, d] = x.dims();
        let dh = d / self.heads;
        // (B, N, 3d) -> (3, B, H, N, dh)
        let qkv = self
            .qkv
            .forward(x)
            .reshape([b, n, 3, self.heads, dh])
            .permute([2, 0, 3, 1, 4]);
        let part = |i: usize| {
            qkv.clone()
                .slice([i..i + 1, 0..b, 0..self.heads, 0..n, 0..dh])
                .reshape([b, self.heads, n, dh])
        };
        let (q, k, v) = (part(0), part(1), part(2));
        let scale = (dh as f64).sqrt().recip();
        let weights = softmax(q.matmul(k.swap_dims(2, 3)) * scale, 3);
        let out = weights.matmul(v).swap_dims(1, 2).reshape([b, n, d]);
        self.proj.forward(out)
    }
}

#[derive(Module, Debug)]
pub struct VitMlp {
    pub fc1: Linear,
    pub act: Gelu,
    pub fc2: Linear,
}

/// x + ls1(attn(norm1(x))), then x + ls2(mlp(norm2(x))).
#[derive(Module, Debug)]
pub struct VitBlock {
    pub norm1: LayerNorm,
    pub attn: VitAttention,
    pub ls1: LayerScale,
    pub norm2: LayerNorm,
    pub mlp: VitMlp,
    pub ls2: LayerScale,
}

impl VitBlock {
    fn new(dim: usize, heads: usize, mlp_ratio: usize, device: &Device) -> Self {
        let scale = || LayerScale {
            gamma: Param::from_tensor(Tensor::ones([dim], device) * 1e-5),
        };
        Self {
            norm1: layer_norm(dim, device),
            attn: VitAttention {
                qkv: LinearConfig::new(dim, 3 * dim).init(device),
                proj: LinearConfig::new(dim, dim).init(device),
                heads,
            },
            ls1: scale(),
            norm2: layer_norm(dim, device),
            mlp: VitMlp {
                fc1: LinearConfig::new(dim, mlp_ratio * dim).init(device),
                act: Gelu::new(),
                fc2: LinearConfig::new(mlp_ratio * dim, dim).init(device),
            },
            ls2: scale(),
        }
    }

    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let x = x.clone() + self.ls1.forward(self.attn.forward(self.norm1.forward(x)));
        let h = self.mlp.fc1.forward(self.norm2.forward(x.clone()));
        x.clone() + self.ls2.forward(self.mlp.fc2.forward(self.mlp.act.forward(h)))
    }
}

#[derive(Module, Debug)]
pub struct DinoV2 {
    pub patch_embed: PatchEmbed,
    /// (1, 1, d)
    pub cls_token: Param<Tensor<3>>,
    /// (1, 1 + G*G, d): CLS position, then the G x G grid row-major.
    pub pos_embed: Param<Tensor<3>>,
    pub blocks: Vec<VitBlock>,
    pub norm: LayerNorm,
    #[module(skip)]
    config: DinoV2Config,
}

/// The public checkpoint's keys are our field paths, except these, which we do not use.
const UNUSED_KEYS: &[&str] = &[r"^mask_token$"];

impl DinoV2 {
    pub fn config(&self) -> &DinoV2Config {
        &self.config
    }

    /// Loads a safetensors conversion of the public checkpoint (`dinov2_vits14_pretrain.pth`);
    /// every parameter must be present with its shape. `mask_token` (used only in pretraining) is
    /// skipped.
    pub fn load_pytorch_weights(self, source: WeightSource) -> Result<Self, WeightError> {
        let keys = KeyMap {
            rules: &[],
            ignored: UNUSED_KEYS,
        };
        load_pytorch_weights(self, source, keys)
    }

    /// Position embeddings for a gh x gw patch grid: (1, 1 + gh*gw, d). The stored grid is
    /// resized when it differs, exactly as the public code does (see [`resize_bicubic`]).
    fn position_embeddings(&self, gh: usize, gw: usize) -> Tensor<3> {
        let g = self.config.position_grid;
        let d = self.config.dim;
        let pos = self.pos_embed.val();
        if gh == g && gw == g {
            return pos;
        }
        let device = pos.device();
        let cls = pos.clone().slice([0..1, 0..1, 0..d]);
        // (1, G*G, d): row-major grid, channels last
        let grid = pos
            .slice([0..1, 1..1 + g * g, 0..d])
            .into_data()
            .try_to_vec::<f32>();
        let grid = grid.unwrap_or_else(|e| unreachable!("f32 position embeddings: {e:?}"));
        let offset = self.config.interpolate_offset;
        let scale = [(gh as f64 + offset) / g as f64, (gw as f64 + offset) / g as f64];
        let resized = resize_bicubic(&grid, [g, g], d, [gh, gw], scale);
        let resized = Tensor::from_data(TensorData::new(resized, [1, gh * gw, d]), &device);
        Tensor::cat(vec![cls, resized], 1)
    }

    /// images (B, 3, H, W), ImageNet-normalised, H and W multiples of the patch size
    /// -> patch features (B, d, H/14, W/14)
    pub fn forward(&self, images: Tensor<4>) -> Tensor<4> {
        let [b, _, _, _] = images.dims();
        let d = self.config.dim;
        // (B, d, gh, gw) -> (B, gh*gw, d)
        let patches = crate::conv_grad::conv2d(&self.patch_embed.proj, images);
        let [_, _, gh, gw] = patches.dims();
        let tokens = patches.reshape([b, d, gh * gw]).swap_dims(1, 2);
        let mut x = Tensor::cat(vec![self.cls_token.val().expand([b, 1, d]), tokens], 1)
            + self.position_embeddings(gh, gw);
        for block in &self.blocks {
            x = block.forward(x);
        }
        let x = self.norm.forward(x);
        // drop CLS; (B, gh*gw, d) -> (B, d, gh, gw)
        x.slice([0..b, 1..1 + gh * gw, 0..d])
            .swap_dims(1, 2)
            .reshape([b, d, gh, gw])
    }
}

/// PyTorch's `interpolate(mode="bicubic", align_corners=False, antialias=False)` with an explicit
/// `scale_factor` (output / input), on a channels-last grid.
///
/// grid (h_in * w_in * C) -> (h_out * w_out * C). Source coordinate (dst + 0.5) / scale - 0.5,
/// Keys' cubic convolution with A = -0.75, taps clamped at the border.
pub fn resize_bicubic(
    grid: &[f32],
    [h_in, w_in]: [usize; 2],
    channels: usize,
    [h_out, w_out]: [usize; 2],
    scale: [f64; 2],
) -> Vec<f32> {
    // (first tap index, four weights) per output coordinate along one axis
    let taps = |n_out: usize, scale: f64| -> Vec<(isize, [f64; 4])> {
        (0..n_out)
            .map(|o| {
                let src = (o as f64 + 0.5) / scale - 0.5;
                let base = src.floor();
                (base as isize - 1, cubic_weights(src - base))
            })
            .collect()
    };
    let (rows, cols) = (taps(h_out, scale[0]), taps(w_out, scale[1]));
    let clamp = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    let mut out = vec![0.0f32; h_out * w_out * channels];
    for (oy, (y0, wy)) in rows.iter().enumerate() {
        for (ox, (x0, wx)) in cols.iter().enumerate() {
            let dst = &mut out[(oy * w_out + ox) * channels..][..channels];
            for (ty, wy) in wy.iter().enumerate() {
                let y = clamp(y0 + ty as isize, h_in);
                for (tx, wx) in wx.iter().enumerate() {
                    let x = clamp(x0 + tx as isize, w_in);
                    let src = &grid[(y * w_in + x) * channels..][..channels];
                    let w = (wy * wx) as f32;
                    dst.iter_mut().zip(src).for_each(|(d, s)| *d += w * s);
                }
            }
        }
    }
    out
}

/// Weights of the taps at -1, 0, 1, 2 for a fractional offset t in [0, 1) (A = -0.75).
fn cubic_weights(t: f64) -> [f64; 4] {
    const A: f64 = -0.75;
    let near = |x: f64| ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let far = |x: f64| ((A * x - 5.0 * A) * x + 8.0 * A) * x - 4.0 * A;
    [far(t + 1.0), near(t), near(1.0 - t), far(2.0 - t)]
}
