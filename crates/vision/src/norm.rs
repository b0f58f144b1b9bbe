//! The normalisation of ResNet18: GroupNorm for training from scratch, frozen BatchNorm (a fixed
//! per-channel affine map from pretrained running statistics) when pretrained weights are loaded,
//! which inference folds into the convolution before it ([`fold_batch_norm`]).

use burn::module::Param;
use burn::nn::conv::Conv2d;
use burn::nn::{GroupNorm, GroupNormConfig, Identity};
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

    /// The per-channel (scale, shift) of y = x * scale + shift, each (C).
    pub fn affine(&self) -> (Tensor<1>, Tensor<1>) {
        let scale = self.weight.val() / (self.running_var.val() + 1e-5).sqrt();
        let shift = self.bias.val() - self.running_mean.val() * scale.clone();
        (scale, shift)
    }

    /// (B, C, H, W) -> (B, C, H, W)
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let c = self.weight.dims()[0];
        let (scale, shift) = self.affine();
        x * scale.reshape([1, c, 1, 1]) + shift.reshape([1, c, 1, 1])
    }
}

#[derive(Module, Debug)]
pub enum Norm2d {
    Group(GroupNorm),
    FrozenBatch(FrozenBatchNorm2d),
    /// A frozen BatchNorm folded into the convolution before it: nothing is left to apply.
    /// Inference only (a folded network is never trained or saved).
    Folded(Identity),
}

/// `conv` then `norm` as one convolution: a frozen BatchNorm's affine goes into the weights and
/// bias (W' = W * scale per output channel, b' = b * scale + shift), and the norm becomes
/// [`Norm2d::Folded`]. Other norms are returned as they are. The result's parameters need no
/// gradient.
pub fn fold_batch_norm(conv: Conv2d, norm: Norm2d) -> (Conv2d, Norm2d) {
    let Norm2d::FrozenBatch(bn) = norm else {
        return (conv, norm);
    };
    let (scale, shift) = bn.affine();
    let c_out = scale.dims()[0];
    let bias = match &conv.bias {
        Some(b) => b.val() * scale.clone() + shift,
        None => shift,
    };
    let weight = conv.weight.val() * scale.reshape([c_out, 1, 1, 1]);
    let folded = Conv2d {
        weight: Param::from_tensor(weight).set_require_grad(false),
        bias: Some(Param::from_tensor(bias).set_require_grad(false)),
        ..conv
    };
    (folded, Norm2d::Folded(Identity::new()))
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
            Self::Folded(_) => x,
        }
    }
}
