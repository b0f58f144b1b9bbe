//! The pretrained Vision Transformers of the backbone study (DINOv2, OpenCLIP ViT-B/16,
//! SigLIP So400m/14) as frozen patch-feature extractors.
//!
//! One architecture with the switches of [`VitConfig`]: a p x p / p patch embedding, an
//! optional CLS token, learned absolute position embeddings for a stored G x G grid, resized
//! bicubically to the input's grid as the layout's reference code does, an optional LayerNorm
//! before the blocks, pre-LN blocks (fused qkv attention, MLP, optional LayerScale) and a final
//! LayerNorm over every token. The output is the normed patch tokens as a feature map
//! (DINOv2's `x_norm_patchtokens`, open_clip's `tokens`, SigLIP's `last_hidden_state`).
//!
//! Field names are facebookresearch/dinov2's; [`VitLayout`] maps the other publishers' keys
//! onto them. Weights come from local safetensors files ([`Vit::load_pytorch_weights`]);
//! library code never downloads.

mod config;
mod layout;
mod resize;

pub use config::{PixelStats, PositionResize, VitActivation, VitConfig};
pub use layout::VitLayout;
pub use resize::resize_bicubic;

use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{gelu, sigmoid};
use sp_weights::{WeightError, WeightSource, checkpoint_keys, load_pytorch_weights};

use crate::VisionError;

impl VitConfig {
    /// Random weights (for tests and for shapes; load a checkpoint for features that mean anything).
    pub fn init(&self, device: &Device) -> Result<Vit, VisionError> {
        self.validate()?;
        let d = self.dim;
        let p = self.patch_size;
        let normal = |shape: [usize; 2]| {
            Tensor::<2>::random(shape, burn::tensor::Distribution::Normal(0.0, 0.02), device)
        };
        Ok(Vit {
            patch_embed: PatchEmbed {
                proj: Conv2dConfig::new([3, d], [p, p])
                    .with_stride([p, p])
                    .with_bias(self.patch_bias)
                    .init(device),
            },
            cls_token: self
                .class_token
                .then(|| Param::from_tensor(normal([1, d]).reshape([d]))),
            pos_embed: Param::from_tensor(normal([self.positions(), d])),
            norm_pre: self.norm_pre.then(|| self.layer_norm(device)),
            blocks: (0..self.depth).map(|_| VitBlock::new(self, device)).collect(),
            norm: self.layer_norm(device),
            config: self.clone(),
        })
    }

    fn layer_norm(&self, device: &Device) -> LayerNorm {
        LayerNormConfig::new(self.dim)
            .with_epsilon(self.norm_eps)
            .init(device)
    }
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

/// Multi-head self-attention with one fused qkv projection (q, k, v in that order).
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
        let out = crate::attention::scaled_dot_product(q, k, v)
            .swap_dims(1, 2)
            .reshape([b, n, d]);
        self.proj.forward(out)
    }
}

#[derive(Module, Debug)]
pub struct VitMlp {
    pub fc1: Linear,
    pub fc2: Linear,
    #[module(skip)]
    activation: VitActivation,
}

impl VitMlp {
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let h = self.fc1.forward(x);
        let h = match self.activation {
            VitActivation::Gelu => gelu(h),
            VitActivation::GeluTanh => {
                let inner =
                    (h.clone() + h.clone().powf_scalar(3.0) * 0.044715) * (2.0 / std::f64::consts::PI).sqrt();
                h * (inner.tanh() + 1.0) * 0.5
            }
            VitActivation::QuickGelu => h.clone() * sigmoid(h * 1.702),
        };
        self.fc2.forward(h)
    }
}

/// x + ls1(attn(norm1(x))), then x + ls2(mlp(norm2(x))); without LayerScale, ls is identity.
#[derive(Module, Debug)]
pub struct VitBlock {
    pub norm1: LayerNorm,
    pub attn: VitAttention,
    pub ls1: Option<LayerScale>,
    pub norm2: LayerNorm,
    pub mlp: VitMlp,
    pub ls2: Option<LayerScale>,
}

impl VitBlock {
    fn new(config: &VitConfig, device: &Device) -> Self {
        let d = config.dim;
        let scale = || {
            config.layer_scale.then(|| LayerScale {
                gamma: Param::from_tensor(Tensor::ones([d], device) * 1e-5),
            })
        };
        Self {
            norm1: config.layer_norm(device),
            attn: VitAttention {
                qkv: LinearConfig::new(d, 3 * d).init(device),
                proj: LinearConfig::new(d, d).init(device),
                heads: config.heads,
            },
            ls1: scale(),
            norm2: config.layer_norm(device),
            mlp: VitMlp {
                fc1: LinearConfig::new(d, config.mlp_hidden).init(device),
                fc2: LinearConfig::new(config.mlp_hidden, d).init(device),
                activation: config.activation,
            },
            ls2: scale(),
        }
    }

    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let scaled = |ls: &Option<LayerScale>, h: Tensor<3>| match ls {
            Some(ls) => ls.forward(h),
            None => h,
        };
        let x = x.clone() + scaled(&self.ls1, self.attn.forward(self.norm1.forward(x)));
        x.clone() + scaled(&self.ls2, self.mlp.forward(self.norm2.forward(x)))
    }
}

#[derive(Module, Debug)]
pub struct Vit {
    pub patch_embed: PatchEmbed,
    /// (d)
    pub cls_token: Option<Param<Tensor<1>>>,
    /// ([1 +] G*G, d): the CLS position (when there is a CLS token), then the G x G grid row-major.
    pub pos_embed: Param<Tensor<2>>,
    pub norm_pre: Option<LayerNorm>,
    pub blocks: Vec<VitBlock>,
    pub norm: LayerNorm,
    #[module(skip)]
    config: VitConfig,
}

impl Vit {
    pub fn config(&self) -> &VitConfig {
        &self.config
    }

    /// Loads a local safetensors file in any of the [`VitLayout`]s (told apart by its keys);
    /// every parameter must be present with its shape, and every key used or known to be
    /// unused (pretraining's `mask_token`, pooling heads). Position embeddings are then resized
    /// as the layout's reference code resizes them.
    pub fn load_pytorch_weights(mut self, source: WeightSource) -> Result<Self, WeightError> {
        let keys = checkpoint_keys(&source)?;
        let layout = VitLayout::detect(&keys).ok_or_else(|| WeightError {
            origin: source.origin(),
            reason: format!(
                "not a ViT checkpoint of a known layout ({}); its first keys: {}",
                VitLayout::ALL.map(|l| l.to_string()).join(", "),
                keys.iter().take(6).cloned().collect::<Vec<_>>().join(", ")
            ),
        })?;
        self.config.position_resize = layout.position_resize();
        load_pytorch_weights(self, source, layout.key_map())
    }

    /// Position embeddings for a gh x gw patch grid: ([1 +] gh*gw, d). The stored grid is
    /// resized when it differs (see [`resize_bicubic`]).
    fn position_embeddings(&self, gh: usize, gw: usize) -> Tensor<2> {
        let g = self.config.position_grid;
        let d = self.config.dim;
        let pos = self.pos_embed.val();
        if gh == g && gw == g {
            return pos;
        }
        let device = pos.device();
        let prefix = usize::from(self.config.class_token);
        // (G*G, d): row-major grid, channels last
        let grid = pos
            .clone()
            .slice([prefix..prefix + g * g, 0..d])
            .into_data()
            .try_to_vec::<f32>();
        let grid = grid.unwrap_or_else(|e| unreachable!("f32 position embeddings: {e:?}"));
        let scale = |out: usize| match self.config.position_resize {
            PositionResize::ScaleOffset(offset) => (out as f64 + offset) / g as f64,
            PositionResize::ToSize => out as f64 / g as f64,
        };
        let resized = resize_bicubic(&grid, [g, g], d, [gh, gw], [scale(gh), scale(gw)]);
        let resized = Tensor::from_data(TensorData::new(resized, [gh * gw, d]), &device);
        Tensor::cat(vec![pos.slice([0..prefix, 0..d]), resized], 0)
    }

    /// images (B, 3, H, W), normalised with [`VitConfig::pixels`], H and W multiples of the
    /// patch size -> patch features (B, d, H/p, W/p)
    pub fn forward(&self, images: Tensor<4>) -> Tensor<4> {
        self.forward_taps(images, &[self.config.depth]).swap_remove(0)
    }

    /// The patch features after each of the blocks `taps` names (k: after the first k blocks,
    /// 1..=depth, increasing), each through the final LayerNorm as DINOv2's
    /// `get_intermediate_layers(norm=True)` gives them: images as [`Self::forward`] takes them
    /// -> one (B, d, H/p, W/p) per tap. The blocks after the last tap are not run.
    pub fn forward_taps(&self, images: Tensor<4>, taps: &[usize]) -> Vec<Tensor<4>> {
        assert!(
            taps.windows(2).all(|w| w[0] < w[1])
                && taps.first().is_some_and(|&t| t >= 1)
                && taps.last().is_some_and(|&t| t <= self.config.depth),
            "taps {taps:?} must increase within 1..={}",
            self.config.depth
        );
        let [b, _, _, _] = images.dims();
        let d = self.config.dim;
        // (B, d, gh, gw) -> (B, gh*gw, d)
        let patches = crate::conv_grad::conv2d(&self.patch_embed.proj, images);
        let [_, _, gh, gw] = patches.dims();
        let tokens = patches.reshape([b, d, gh * gw]).swap_dims(1, 2);
        let mut x = match &self.cls_token {
            Some(cls) => Tensor::cat(vec![cls.val().reshape([1, 1, d]).expand([b, 1, d]), tokens], 1),
            None => tokens,
        };
        x = x + self.position_embeddings(gh, gw).unsqueeze::<3>();
        if let Some(norm) = &self.norm_pre {
            x = norm.forward(x);
        }
        let prefix = usize::from(self.config.class_token);
        // normed, without CLS; (B, gh*gw, d) -> (B, d, gh, gw)
        let patch_map = |x: Tensor<3>| {
            self.norm
                .forward(x)
                .slice([0..b, prefix..prefix + gh * gw, 0..d])
                .swap_dims(1, 2)
                .reshape([b, d, gh, gw])
        };
        let mut outputs = Vec::with_capacity(taps.len());
        for (k, block) in self.blocks.iter().enumerate().take(taps[taps.len() - 1]) {
            x = block.forward(x);
            if taps.contains(&(k + 1)) {
                outputs.push(patch_map(x.clone()));
            }
        }
        outputs
    }
}
