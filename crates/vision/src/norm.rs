//! The normalisation of ResNet18: GroupNorm for training from scratch, frozen BatchNorm (a fixed
//! per-channel affine map from pretrained running statistics) when pretrained weights are loaded.

use burn::module::Param;
use burn::nn::{GroupNorm, GroupNormConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};

/// Which normalisation the backbone uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormKind {
    /// GroupNorm with C/16 groups (Diffusion Policy's `replace_bn_with_gn`).
    Group,
    /// BatchNorm frozen at its running statistics.
    FrozenBatch,
}

/// y = (x - mean) / sqrt(var + eps) * weight + bias with fixed statistics; no parameter trains.
#[derive(Module, Debug)]
pub struct FrozenBatchNorm2d {
    pub weight: Param<Tensor<1>>,
    pub bias: Param<Tensor<1>>,
    pub running_mean: Param<Tensor<1>>,
    pub running_var: Param<Tensor<1>>,
}

impl FrozenBatchNorm2d {
    pub fn new(channels: usize, device: &Device) -> Self {
        let frozen = |value: f32| {
            Param::from_tensor(Tensor::<1>::full([channels], value, device)).set_require_grad(false)
        };
        Self {
            weight: frozen(1.0),
            bias: frozen(0.0),
            running_mean: frozen(0.0),
            running_var: frozen(1.0),
        }
    }

    /// (B, C, H, W) -> (B, C, H, W)
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let c = self.weight.dims()[0];
        let scale = self.weight.val() / (self.running_var.val() + 1e-5).sqrt();
        let shift = self.bias.val() - self.running_mean.val() * scale.clone();
        x * scale.reshape([1, c, 1, 1]) + shift.reshape([1, c, 1, 1])
    }
}

#[derive(Module, Debug)]
pub enum Norm2d {
    Group(GroupNorm),
    FrozenBatch(FrozenBatchNorm2d),
}

impl Norm2d {
    pub fn new(kind: NormKind, channels: usize, device: &Device) -> Self {
        match kind {
            NormKind::Group => Self::Group(GroupNormConfig::new(channels / 16, channels).init(device)),
            NormKind::FrozenBatch => Self::FrozenBatch(FrozenBatchNorm2d::new(channels, device)),
        }
    }

    /// (B, C, H, W) -> (B, C, H, W)
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Self::Group(norm) => norm.forward(x),
            Self::FrozenBatch(norm) => norm.forward(x),
        }
    }
}
