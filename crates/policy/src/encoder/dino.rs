//! Frozen DINOv2 features for external views, brought to the stereo token grid (paper, app. A):
//! images resized to the ViT's input, patch tokens upsampled to `stride` x the token grid, and a
//! trainable `stride` x `stride` convolution with stride `stride` (4x4/4 at P2 tokens) down to the
//! grid, where they are concatenated with the CNN features.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use serde::{Deserialize, Serialize};
use sp_vision::{Vit, VitConfig};
use sp_weights::{WeightError, WeightSource};

use super::PretrainedFile;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DinoFeaturesConfig {
    pub vit: VitConfig,
    /// Side of the square ViT input the images are resized to (224).
    pub input_size: usize,
    /// Channels of the trainable down-convolution, concatenated with the CNN's.
    pub channels: usize,
    /// Indices of the external views that get these features (wrist views do not).
    pub views: Vec<usize>,
    /// The file the ViT's weights come from (see [`super::pretrained`]); without one the ViT
    /// keeps random weights, which only tests want.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights: Option<PretrainedFile>,
}

impl DinoFeaturesConfig {
    /// ViT-S/14 at 224 px on the given views, 256 channels.
    pub fn paper(views: Vec<usize>) -> Self {
        Self {
            vit: VitConfig::dinov2_vits14(),
            input_size: 224,
            channels: 256,
            views,
            weights: None,
        }
    }
}

#[derive(Module, Debug)]
pub struct DinoFeatures {
    /// Frozen: its parameters never require gradients.
    pub vit: Vit,
    pub down: Conv2d,
    #[module(skip)]
    input_size: usize,
    #[module(skip)]
    stride: usize,
}

impl DinoFeatures {
    /// `stride`: pixels per token of the grid the features go to.
    pub fn new(
        config: &DinoFeaturesConfig,
        stride: usize,
        device: &Device,
    ) -> Result<Self, sp_vision::VisionError> {
        let vit = config.vit.init(device)?.no_grad();
        Ok(Self {
            vit,
            down: Conv2dConfig::new([config.vit.dim, config.channels], [stride, stride])
                .with_stride([stride, stride])
                .init(device),
            input_size: config.input_size,
            stride,
        })
    }

    /// Replaces the ViT's random weights with a local copy of the public checkpoint.
    pub fn load_vit(mut self, source: WeightSource) -> Result<Self, WeightError> {
        self.vit = self.vit.load_pytorch_weights(source)?.no_grad();
        Ok(self)
    }

    /// images (N, 3, h, w) in [-1, 1], token grid [gh, gw] -> (N, channels, gh, gw)
    pub fn forward(&self, images: Tensor<4>, [gh, gw]: [usize; 2]) -> Tensor<4> {
        let device = images.device();
        let stats = |v: [f32; 3]| Tensor::<1>::from_floats(v, &device).reshape([1, 3, 1, 1]);
        let pixels = self.vit.config().pixels;
        // [-1, 1] -> [0, 1] -> normalised as the ViT's weights were trained
        let x = ((images.detach() + 1.0) * 0.5 - stats(pixels.mean)) / stats(pixels.std);
        let bilinear = |size: [usize; 2]| {
            InterpolateOptions::new(InterpolateMode::Bilinear)
                .with_align_corners(false)
                .with_output_size(size)
        };
        let x = interpolate(x, bilinear([self.input_size, self.input_size]));
        let patches = self.vit.forward(x).detach();
        let up = interpolate(patches, bilinear([gh * self.stride, gw * self.stride]));
        sp_vision::conv_grad::conv2d(&self.down, up)
    }
}
