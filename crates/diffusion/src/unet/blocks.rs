//! The UNet's building blocks: Conv1d-GroupNorm-Mish and the FiLM-conditioned residual block.

use burn::nn::conv::{Conv1d, Conv1dConfig};
use burn::nn::{GroupNorm, GroupNormConfig, Linear, LinearConfig, PaddingConfig1d};
use burn::prelude::*;
use burn::tensor::activation::mish;

/// Conv1d (same padding) -> GroupNorm -> Mish. (B, C_in, T) -> (B, C_out, T)
#[derive(Module, Debug)]
pub struct Conv1dBlock {
    pub conv: Conv1d,
    pub norm: GroupNorm,
}

impl Conv1dBlock {
    pub fn new(
        channels_in: usize,
        channels_out: usize,
        kernel_size: usize,
        n_groups: usize,
        device: &Device,
    ) -> Self {
        let pad = kernel_size / 2;
        Self {
            conv: Conv1dConfig::new(channels_in, channels_out, kernel_size)
                .with_padding(PaddingConfig1d::Explicit(pad, pad))
                .init(device),
            norm: GroupNormConfig::new(n_groups, channels_out).init(device),
        }
    }

    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [_, _, k] = self.conv.weight.dims();
        mish(
            self.norm
                .forward(super::conv_gemm::conv1d_same(&self.conv, x, k / 2)),
        )
    }
}

/// Residual block with FiLM: `h = block1(x); h = scale * h + bias; h = block2(h) + res(x)`,
/// where `[scale, bias] = Linear(Mish(cond))` (scale first, raw, as the reference with
/// `cond_predict_scale=True`). The residual is a 1x1 conv when the channel count changes.
#[derive(Module, Debug)]
pub struct FilmResidualBlock {
    pub block1: Conv1dBlock,
    pub block2: Conv1dBlock,
    /// Linear(cond_dim, 2 * C_out), applied to Mish(cond).
    pub cond_encoder: Linear,
    pub residual_conv: Option<Conv1d>,
    #[module(skip)]
    channels_out: usize,
}

impl FilmResidualBlock {
    pub fn new(
        channels_in: usize,
        channels_out: usize,
        cond_dim: usize,
        kernel_size: usize,
        n_groups: usize,
        device: &Device,
    ) -> Self {
        Self {
            block1: Conv1dBlock::new(channels_in, channels_out, kernel_size, n_groups, device),
            block2: Conv1dBlock::new(channels_out, channels_out, kernel_size, n_groups, device),
            cond_encoder: LinearConfig::new(cond_dim, 2 * channels_out).init(device),
            residual_conv: (channels_in != channels_out)
                .then(|| Conv1dConfig::new(channels_in, channels_out, 1).init(device)),
            channels_out,
        }
    }

    /// FiLM parameters from the whole condition, as the reference computes them.
    ///
    /// mish_cond (B, E + G) -> film (B, 2 C_out)
    pub fn film(&self, mish_cond: Tensor<2>) -> Tensor<2> {
        self.cond_encoder.forward(mish_cond)
    }

    /// The observation half of the FiLM projection plus its bias: constant across the
    /// denoising steps of one sample call. mish_global (B, G) -> (B, 2 C_out)
    pub fn film_observation_part(&self, mish_global: Tensor<2>, step_embed_dim: usize) -> Tensor<2> {
        let weight = self.cond_encoder.weight.val(); // (E + G, 2 C_out)
        let [rows, cols] = weight.dims();
        let obs_weight = weight.slice([step_embed_dim..rows, 0..cols]);
        let out = mish_global.matmul(obs_weight);
        match &self.cond_encoder.bias {
            Some(bias) => out + bias.val().unsqueeze_dim::<2>(0),
            None => out,
        }
    }

    /// The step half of the FiLM projection (no bias). mish_step (B, E) -> (B, 2 C_out)
    pub fn film_step_part(&self, mish_step: Tensor<2>) -> Tensor<2> {
        let weight = self.cond_encoder.weight.val();
        let [_, cols] = weight.dims();
        let [_, step_dim] = mish_step.dims();
        mish_step.matmul(weight.slice([0..step_dim, 0..cols]))
    }

    /// x (B, C_in, T), film (B, 2 C_out) -> (B, C_out, T)
    pub fn forward(&self, x: Tensor<3>, film: Tensor<2>) -> Tensor<3> {
        let c = self.channels_out;
        let [b, _] = film.dims();
        let h = self.block1.forward(x.clone());
        // (B, 2C) -> (B, 2, C, 1): scale = [:, 0], bias = [:, 1]
        let film = film.reshape([b, 2, c, 1]);
        let scale = film.clone().slice([0..b, 0..1, 0..c]).reshape([b, c, 1]);
        let bias = film.slice([0..b, 1..2, 0..c]).reshape([b, c, 1]);
        let h = self.block2.forward(h * scale + bias);
        let residual = match &self.residual_conv {
            Some(conv) => conv.forward(x),
            None => x,
        };
        h + residual
    }
}
