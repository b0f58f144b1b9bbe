//! Feature Pyramid Network (Lin et al. 2017) as torchvision's `FeaturePyramidNetwork` without
//! extra blocks: 1x1 lateral convs to one width, nearest top-down upsampling, 3x3 output convs.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};

use crate::conv_grad::conv2d;

#[derive(Module, Debug)]
pub struct Fpn {
    /// 1x1 conv C_i -> width, per level.
    pub inner_blocks: Vec<Conv2d>,
    /// 3x3 conv width -> width, per level.
    pub layer_blocks: Vec<Conv2d>,
}

impl Fpn {
    pub fn new(in_channels: &[usize], width: usize, device: &Device) -> Self {
        Self {
            inner_blocks: in_channels
                .iter()
                .map(|&c| Conv2dConfig::new([c, width], [1, 1]).init(device))
                .collect(),
            layer_blocks: in_channels
                .iter()
                .map(|_| {
                    Conv2dConfig::new([width, width], [3, 3])
                        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                        .init(device)
                })
                .collect(),
        }
    }

    /// [C2..C5] (B, C_i, H_i, W_i) -> [P2..P5] (B, width, H_i, W_i)
    pub fn forward(&self, features: &[Tensor<4>]) -> Vec<Tensor<4>> {
        self.forward_from(features, 0)
    }

    /// Only the levels from `first` up (0 = P2): the top-down path stops there, so a coarse
    /// token level costs no finer convolutions. -> [P_{first+2}..P5]
    pub fn forward_from(&self, features: &[Tensor<4>], first: usize) -> Vec<Tensor<4>> {
        let n = features.len();
        let mut last = conv2d(&self.inner_blocks[n - 1], features[n - 1].clone());
        let mut results = vec![conv2d(&self.layer_blocks[n - 1], last.clone())];
        for i in (first..n - 1).rev() {
            let lateral = conv2d(&self.inner_blocks[i], features[i].clone());
            let [_, _, h, w] = lateral.dims();
            let top_down = interpolate(
                last,
                InterpolateOptions::new(InterpolateMode::Nearest).with_output_size([h, w]),
            );
            last = lateral + top_down;
            results.insert(0, conv2d(&self.layer_blocks[i], last.clone()));
        }
        results
    }
}
