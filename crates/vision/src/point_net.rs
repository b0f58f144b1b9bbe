//! Point-cloud encoders of the paper's explicit-3D baselines: a per-point MLP, a max-pool over the
//! points, a projection.
//!
//! - [`PointNetConfig::pcd_pointnet`] (PCD-PointNet): xyz + rgb, Linear 6-256-256-256 each
//!   followed by GELU, max-pool, Linear(256, 128).
//! - [`PointNetConfig::dp3`] (DP3's `PointNetEncoderXYZ`): xyz, Linear 3-64-128-256 each followed
//!   by LayerNorm and ReLU, max-pool, Linear(256, 64) + LayerNorm.
//!
//! Parameter names follow the reference code's `nn.Sequential` indices through
//! [`PointNet::torch_key_rules`], so its state dicts load as they are.

use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{gelu, relu};
use serde::{Deserialize, Serialize};

/// How the per-point layers are joined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PointMlpStyle {
    /// Linear, GELU after every layer.
    Gelu,
    /// Linear, LayerNorm, ReLU after every layer (DP3).
    LayerNormRelu,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointNetConfig {
    /// Channels per point: 3 (xyz) or 6 (xyz + rgb).
    pub in_channels: usize,
    /// Widths of the per-point layers.
    pub widths: Vec<usize>,
    pub style: PointMlpStyle,
    pub out_dim: usize,
    /// LayerNorm after the projection (DP3's `final_norm = "layernorm"`).
    pub final_norm: bool,
}

impl PointNetConfig {
    /// PCD-PointNet of the paper's comparison: xyz + rgb, 6-256-256-256 (GELU), 128 out.
    pub fn pcd_pointnet() -> Self {
        Self {
            in_channels: 6,
            widths: vec![256, 256, 256],
            style: PointMlpStyle::Gelu,
            out_dim: 128,
            final_norm: false,
        }
    }

    /// DP3's PointNetEncoderXYZ: xyz, 3-64-128-256 (LayerNorm + ReLU), Linear(256, 64) + LayerNorm.
    pub fn dp3() -> Self {
        Self {
            in_channels: 3,
            widths: vec![64, 128, 256],
            style: PointMlpStyle::LayerNormRelu,
            out_dim: 64,
            final_norm: true,
        }
    }

    pub fn init(&self, device: &Device) -> PointNet {
        let mut layers = Vec::new();
        let mut norms = Vec::new();
        let mut width = self.in_channels;
        for &next in &self.widths {
            layers.push(LinearConfig::new(width, next).init(device));
            if self.style == PointMlpStyle::LayerNormRelu {
                norms.push(LayerNormConfig::new(next).init(device));
            }
            width = next;
        }
        PointNet {
            layers,
            norms,
            projection: LinearConfig::new(width, self.out_dim).init(device),
            final_norm: self
                .final_norm
                .then(|| LayerNormConfig::new(self.out_dim).init(device)),
            config: self.clone(),
        }
    }
}

#[derive(Module, Debug)]
pub struct PointNet {
    pub layers: Vec<Linear>,
    /// One per layer with [`PointMlpStyle::LayerNormRelu`], else empty.
    pub norms: Vec<LayerNorm>,
    pub projection: Linear,
    pub final_norm: Option<LayerNorm>,
    #[module(skip)]
    config: PointNetConfig,
}

impl PointNet {
    pub fn config(&self) -> &PointNetConfig {
        &self.config
    }

    /// points (B, N, C) -> (B, out_dim)
    pub fn forward(&self, points: Tensor<3>) -> Tensor<2> {
        let mut x = points;
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            x = match self.config.style {
                PointMlpStyle::LayerNormRelu => relu(self.norms[i].forward(x)),
                PointMlpStyle::Gelu => gelu(x),
            };
        }
        // (B, N, W) -> (B, W): the largest response over the points
        let [b, _, w] = x.dims();
        let pooled = x.max_dim(1).reshape([b, w]);
        let out = self.projection.forward(pooled);
        match &self.final_norm {
            Some(norm) => norm.forward(out),
            None => out,
        }
    }

    /// (pattern, replacement) rules from the reference `nn.Sequential` names to ours: `mlp.{k}`
    /// holds the Linear layers (and LayerNorms), `final_projection` (`.0` Linear, `.1` LayerNorm
    /// when there is one) the projection.
    pub fn torch_key_rules(config: &PointNetConfig) -> Vec<(String, String)> {
        let per_layer = match config.style {
            PointMlpStyle::Gelu => 2,          // Linear, GELU
            PointMlpStyle::LayerNormRelu => 3, // Linear, LayerNorm, ReLU
        };
        let mut rules = Vec::new();
        for i in 0..config.widths.len() {
            rules.push((
                format!(r"^mlp\.{}\.(.+)$", per_layer * i),
                format!("layers.{i}.$1"),
            ));
            if config.style == PointMlpStyle::LayerNormRelu {
                rules.push((
                    format!(r"^mlp\.{}\.(.+)$", per_layer * i + 1),
                    format!("norms.{i}.$1"),
                ));
            }
        }
        if config.final_norm {
            rules.push((r"^final_projection\.0\.(.+)$".into(), "projection.$1".into()));
            rules.push((r"^final_projection\.1\.(.+)$".into(), "final_norm.$1".into()));
        } else {
            rules.push((r"^final_projection\.(.+)$".into(), "projection.$1".into()));
        }
        rules
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn the_encoding_ignores_the_order_of_the_points() {
        let device = Device::flex();
        for config in [PointNetConfig::pcd_pointnet(), PointNetConfig::dp3()] {
            let net = config.init(&device);
            let points = Tensor::<3>::random(
                [2, 16, config.in_channels],
                Distribution::Normal(0.0, 1.0),
                &device,
            );
            let reversed = points.clone().flip([1]);
            let (a, b) = (net.forward(points), net.forward(reversed));
            assert_eq!(a.dims(), [2, config.out_dim]);
            let error = (a - b).abs().max().into_scalar::<f32>();
            assert!(error < 1e-5, "{config:?}: {error}");
        }
    }
}
