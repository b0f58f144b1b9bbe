//! The Stereo Transformer: token MLP, L [`StereoLayer`]s with 2D RoPE, final LayerNorm, readout.

use burn::module::Param;
use burn::nn::{LayerNorm, LayerNormConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::grid::{GridCache, GridSpec};
use crate::layer::{LayerRope, Mlp};
use crate::{Rope2d, StereoError, StereoLayer};

/// How one vector per view is read out of the two token streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Readout {
    /// A learnable token prepended to the left stream (never rotated).
    Cls,
    /// The mean of every token of both streams (symmetric in left and right).
    Mean,
    /// Each image's mean token, left then right, concatenated (2d wide): the readout that keeps
    /// which image a feature came from; with `layers = 0`, the "no Stereo Transformer" ablation.
    Concat,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StereoTransformerConfig {
    /// C_in: channels of the feature maps the tokens come from.
    pub in_channels: usize,
    /// d: token width.
    pub dim: usize,
    pub heads: usize,
    pub layers: usize,
    pub mlp_ratio: usize,
    /// Width of the per-view output vector (128 in the paper).
    pub out_dim: usize,
    pub readout: Readout,
    /// RoPE frequency base (CroCo's RoPE100).
    pub rope_base: f64,
    /// Also rotate self-attention queries and keys.
    pub rope_in_self_attention: bool,
    /// Add fixed 2D sine-cosine embeddings of the grid position to the tokens of both images
    /// (see [`crate::position`]); `dim` must then be a multiple of 4.
    #[serde(default)]
    pub absolute_positions: bool,
    /// Width of per-pair features the caller joins to the readout before the head (see
    /// [`StereoTransformer::forward_with`]); 0 for none, the paper's setting.
    #[serde(default)]
    pub extra_dim: usize,
    /// Ablation when false: layers without their cross-attention, so no token of one image
    /// ever attends to the other's (self-attention and MLP only).
    #[serde(default = "yes")]
    pub cross_attention: bool,
    /// Ablation when false: no 2D RoPE on any query or key (token positions then come only
    /// from `absolute_positions`, if on).
    #[serde(default = "yes")]
    pub rope: bool,
}

fn yes() -> bool {
    true
}

impl StereoTransformerConfig {
    /// The paper's setting: d 256, 8 heads, 2 layers, MLP x4, 128-d CLS readout.
    pub fn paper(in_channels: usize) -> Self {
        Self {
            in_channels,
            dim: 256,
            heads: 8,
            layers: 2,
            mlp_ratio: 4,
            out_dim: 128,
            readout: Readout::Cls,
            rope_base: 100.0,
            rope_in_self_attention: false,
            absolute_positions: false,
            extra_dim: 0,
            cross_attention: true,
            rope: true,
        }
    }

    /// Width of the readout before the head (without `extra_dim`).
    fn readout_dim(&self) -> usize {
        match self.readout {
            Readout::Concat => 2 * self.dim,
            Readout::Cls | Readout::Mean => self.dim,
        }
    }

    /// Refuses widths the heads and RoPE cannot split, naming the field.
    pub fn validate(&self) -> Result<(), StereoError> {
        if self.heads == 0 || !self.dim.is_multiple_of(self.heads) {
            return Err(StereoError::config(
                "dim",
                format!("{} is not divisible by `heads` {}", self.dim, self.heads),
            ));
        }
        if !(self.dim / self.heads).is_multiple_of(4) {
            return Err(StereoError::config(
                "dim",
                format!(
                    "/ heads = {} must be divisible by 4 for 2D RoPE (two rotated halves of pairs)",
                    self.dim / self.heads
                ),
            ));
        }
        if self.absolute_positions && !self.dim.is_multiple_of(4) {
            return Err(StereoError::config(
                "dim",
                format!(
                    "{} must be a multiple of 4 for sin-cos absolute positions",
                    self.dim
                ),
            ));
        }
        for (field, value) in [("in_channels", self.in_channels), ("out_dim", self.out_dim)] {
            if value == 0 {
                return Err(StereoError::config(field, "must be at least 1"));
            }
        }
        if self.layers == 0 && self.readout != Readout::Concat {
            return Err(StereoError::config(
                "layers",
                "0 (no Stereo Transformer) needs the `concat` readout: without layers a CLS token \
                 reads nothing and a joint mean mixes the two images into one",
            ));
        }
        Ok(())
    }

    pub fn init(&self, device: &Device) -> Result<StereoTransformer, StereoError> {
        self.validate()?;
        let d = self.dim;
        Ok(StereoTransformer {
            token_mlp: Mlp::new(self.in_channels, d, d, device),
            cls: (self.readout == Readout::Cls).then(|| {
                Param::from_tensor(Tensor::<3>::random(
                    [1, 1, d],
                    burn::tensor::Distribution::Normal(0.0, 0.02),
                    device,
                ))
            }),
            layers: (0..self.layers)
                .map(|_| StereoLayer::new(d, self.heads, self.mlp_ratio, self.cross_attention, device))
                .collect(),
            norm: LayerNormConfig::new(d).init(device),
            head: Mlp::new(self.readout_dim() + self.extra_dim, d, self.out_dim, device),
            rope: Rope2d::new(d / self.heads, self.rope_base),
            grids: GridCache::default(),
            config: self.clone(),
        })
    }
}

#[derive(Module, Debug)]
pub struct StereoTransformer {
    /// Linear(C_in, d) - GELU - Linear(d, d), per token.
    pub token_mlp: Mlp,
    /// (1, 1, d), with the `cls` readout.
    pub cls: Option<Param<Tensor<3>>>,
    pub layers: Vec<StereoLayer>,
    pub norm: LayerNorm,
    /// Linear(readout + extra_dim, d) - GELU - Linear(d, out); the readout is d wide (2d for
    /// `concat`).
    pub head: Mlp,
    #[module(skip)]
    rope: Rope2d,
    /// RoPE tables and absolute positions, built once per token grid.
    #[module(skip)]
    grids: GridCache,
    #[module(skip)]
    config: StereoTransformerConfig,
}

impl StereoTransformer {
    pub fn config(&self) -> &StereoTransformerConfig {
        &self.config
    }

    /// Fuses a stereo pair of feature maps.
    ///
    /// left, right (B, C_in, h, w) -> (B, out_dim)
    pub fn forward(&self, left: Tensor<4>, right: Tensor<4>) -> Tensor<2> {
        self.forward_with(left, right, None)
    }

    /// [`Self::forward`], with `extra` (B, extra_dim) features of the same pair joined to the
    /// readout before the head; `None` exactly when the config's `extra_dim` is 0.
    pub fn forward_with(&self, left: Tensor<4>, right: Tensor<4>, extra: Option<Tensor<2>>) -> Tensor<2> {
        let [b, c, h, w] = left.dims();
        let device = left.device();
        // (B, C, h, w) -> (B, h*w, C), row-major tokens
        let tokens = |x: Tensor<4>| self.token_mlp.forward(x.reshape([b, c, h * w]).swap_dims(1, 2));
        let (mut l, mut r) = (tokens(left), tokens(right));
        let tables = self.grids.get(
            [h, w],
            &device,
            GridSpec {
                rope: &self.rope,
                cls: self.cls.is_some(),
                absolute_dim: self.config.absolute_positions.then_some(self.config.dim),
            },
        );
        if let Some(pe) = &tables.absolute {
            (l, r) = (l + pe.clone(), r + pe.clone());
        }
        if let Some(cls) = &self.cls {
            l = Tensor::cat(vec![cls.val().expand([b, 1, self.config.dim]), l], 1);
        }
        let layer_rope = LayerRope {
            left: &tables.left,
            right: &tables.right,
            in_self_attention: self.config.rope && self.config.rope_in_self_attention,
            in_cross_attention: self.config.rope,
        };
        let d = self.config.dim;
        let pooled = match self.config.readout {
            Readout::Cls => {
                // Only the CLS token leaves the last layer: it runs on that token alone.
                let (last, before) = self
                    .layers
                    .split_last()
                    .unwrap_or_else(|| unreachable!("validated: layers >= 1"));
                for layer in before {
                    (l, r) = layer.forward(l, r, layer_rope);
                }
                // (B, 1, d) -> (B, d)
                self.norm
                    .forward(last.forward_first_left(l, r, layer_rope))
                    .reshape([b, d])
            }
            Readout::Mean => {
                for layer in &self.layers {
                    (l, r) = layer.forward(l, r, layer_rope);
                }
                let (l, r) = (self.norm.forward(l), self.norm.forward(r));
                // (B, Nl + Nr, d) -> (B, d)
                Tensor::cat(vec![l, r], 1).mean_dim(1).reshape([b, d])
            }
            Readout::Concat => {
                for layer in &self.layers {
                    (l, r) = layer.forward(l, r, layer_rope);
                }
                // (B, N, d) -> (B, d) per image, then (B, 2d)
                let mean = |x: Tensor<3>| self.norm.forward(x).mean_dim(1).reshape([b, d]);
                Tensor::cat(vec![mean(l), mean(r)], 1)
            }
        };
        let pooled = match extra {
            // (B, d) ++ (B, extra_dim)
            Some(extra) => Tensor::cat(vec![pooled, extra], 1),
            None => pooled,
        };
        self.head.forward(pooled)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    fn small(readout: Readout) -> StereoTransformerConfig {
        StereoTransformerConfig {
            dim: 32,
            heads: 4,
            out_dim: 16,
            readout,
            ..StereoTransformerConfig::paper(8)
        }
    }

    fn max_abs(a: Tensor<2>, b: Tensor<2>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    #[test]
    fn mean_readout_is_symmetric_in_left_and_right() {
        let device = Device::flex();
        let model = small(Readout::Mean).init(&device).unwrap();
        let left = Tensor::<4>::random([2, 8, 3, 4], Distribution::Normal(0.0, 1.0), &device);
        let right = Tensor::<4>::random([2, 8, 3, 4], Distribution::Normal(0.0, 1.0), &device);
        let a = model.forward(left.clone(), right.clone());
        let b = model.forward(right, left);
        assert!(max_abs(a, b) < 1e-5);
    }

    /// The shifted view holds the same features as the left one, only at other columns, so the
    /// output can differ only through the positions (RoPE). At initialisation attention is
    /// nearly uniform and the difference is small: over 400 seeds its max abs was 0.0009 at the
    /// least and 0.0044 at the median (outputs of magnitude ~0.5), so the bound sits well below
    /// that and well above f32 rounding (~1e-7).
    #[test]
    fn output_depends_on_disparity() {
        let device = Device::flex();
        device.seed(3);
        let model = small(Readout::Cls).init(&device).unwrap();
        let image = Tensor::<4>::random([1, 8, 4, 6], Distribution::Normal(0.0, 1.0), &device);
        // The right view of a fronto-parallel scene: the left features shifted by one column.
        let shifted = Tensor::cat(
            vec![
                image.clone().slice([0..1, 0..8, 0..4, 1..6]),
                image.clone().slice([0..1, 0..8, 0..4, 0..1]),
            ],
            3,
        );
        let same = model.forward(image.clone(), image.clone());
        let pair = model.forward(image, shifted);
        assert!(
            max_abs(same.clone(), pair.clone()) > 1e-5,
            "a shifted right view must change the output: {}",
            max_abs(same, pair)
        );
    }

    /// The ablations: without cross-attention the left stream never sees the right image (a
    /// CLS readout is then blind to it), without RoPE a shifted right view still changes the
    /// output through the cross-attention's content, and without layers the concatenated means
    /// keep left and right apart.
    #[test]
    fn the_ablation_switches_cut_what_they_name() {
        let device = Device::flex();
        device.seed(4);
        let image = Tensor::<4>::random([1, 8, 4, 6], Distribution::Normal(0.0, 1.0), &device);
        let other = Tensor::<4>::random([1, 8, 4, 6], Distribution::Normal(0.0, 1.0), &device);
        let no_cross = StereoTransformerConfig {
            cross_attention: false,
            ..small(Readout::Cls)
        }
        .init(&device)
        .unwrap();
        assert!(no_cross.layers[0].cross_attn.is_none());
        let blind = max_abs(
            no_cross.forward(image.clone(), image.clone()),
            no_cross.forward(image.clone(), other.clone()),
        );
        assert!(blind < 1e-6, "the CLS token saw the right image: {blind}");

        // Without RoPE (and without absolute positions) cross-attention cannot tell where the
        // right image's tokens are: reordering them leaves the output as it is; with RoPE the
        // same reordering changes it.
        let reordered = other.clone().flip([3]);
        let moved = |model: &StereoTransformer| {
            max_abs(
                model.forward(image.clone(), other.clone()),
                model.forward(image.clone(), reordered.clone()),
            )
        };
        let rope_off = |readout| StereoTransformerConfig {
            rope: false,
            ..small(readout)
        };
        for readout in [Readout::Cls, Readout::Mean] {
            let no_rope = rope_off(readout).init(&device).unwrap();
            let with_rope = small(readout).init(&device).unwrap();
            assert!(
                moved(&no_rope) < 1e-5,
                "{readout:?}: RoPE was applied: {}",
                moved(&no_rope)
            );
            // Over 400 seeds the least change with RoPE was 1.7e-4 (mean readout; 7.6e-4 CLS).
            assert!(
                moved(&with_rope) > 3e-5,
                "{readout:?}: RoPE had no effect: {}",
                moved(&with_rope)
            );
        }
        let none = StereoTransformerConfig {
            layers: 0,
            ..small(Readout::Concat)
        }
        .init(&device)
        .unwrap();
        assert!(none.layers.is_empty() && none.cls.is_none());
        let swapped = max_abs(
            none.forward(image.clone(), other.clone()),
            none.forward(other, image),
        );
        assert!(
            swapped > 1e-4,
            "concatenation keeps left and right apart: {swapped}"
        );
        let err = StereoTransformerConfig {
            layers: 0,
            ..small(Readout::Cls)
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(err.contains("layers") && err.contains("concat"), "{err}");
    }

    #[test]
    fn refuses_heads_that_do_not_split() {
        let mut config = small(Readout::Cls);
        config.heads = 5;
        assert!(config.validate().unwrap_err().to_string().contains("heads"));
        config.heads = 8; // head dim 4: fine
        assert!(config.validate().is_ok());
        config.heads = 16; // head dim 2: RoPE cannot split it
        assert!(config.validate().unwrap_err().to_string().contains("RoPE"));
    }
}
