//! Frozen DINOv2 features for external views, brought to the stereo token grid (paper, app. A):
//! images resized to the ViT's input, patch tokens upsampled to `stride` x the token grid, and a
//! trainable `stride` x `stride` convolution with stride `stride` (4x4/4 at P2 tokens) down to the
//! grid, where they are concatenated with the CNN features.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::prelude::*;
use serde::{Deserialize, Serialize};
use sp_vision::{Vit, VitConfig};
use sp_weights::{WeightError, WeightSource};

use std::sync::Arc;

use super::PretrainedFile;
use super::feature_cache::{FeatureCache, SharedFeatureCache};
use super::frozen_vit::{bilinear, frozen_vit_features, network_description, new_cache};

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
    /// Memory (MiB) for the frozen ViT's features of every distinct image seen, when the
    /// encoder's crop is the whole image (augmentation off: each epoch shows the same images;
    /// see [`super::feature_cache`]); 0 turns it off.
    #[serde(default = "default_cache_mib")]
    pub cache_mib: usize,
}

pub(super) fn default_cache_mib() -> usize {
    4096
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
            cache_mib: default_cache_mib(),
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
    /// The ViT's features per distinct input image, when augmentation is off.
    #[module(skip)]
    cache: Option<Arc<FeatureCache>>,
    #[module(skip)]
    cache_mib: usize,
    /// What computes the cached features (see [`super::frozen_vit::network_description`]).
    #[module(skip)]
    network: Option<String>,
}

impl DinoFeatures {
    /// `stride`: pixels per token of the grid the features go to; `cached`: keep the ViT's
    /// features per distinct image (the encoder's crop is the whole image).
    pub fn new(
        config: &DinoFeaturesConfig,
        stride: usize,
        cached: bool,
        device: &Device,
    ) -> Result<Self, sp_vision::VisionError> {
        let cache_mib = if cached { config.cache_mib } else { 0 };
        let vit = config.vit.init(device)?.no_grad();
        Ok(Self {
            vit,
            down: Conv2dConfig::new([config.vit.dim, config.channels], [stride, stride])
                .with_stride([stride, stride])
                .init(device),
            input_size: config.input_size,
            stride,
            cache: new_cache(cache_mib),
            cache_mib,
            network: network_description(
                &config.vit,
                config.weights.as_ref(),
                config.input_size,
                &[config.vit.depth],
            ),
        })
    }

    /// Without its feature cache (acting: every frame is new, so entries would only fill memory).
    pub fn without_cache(mut self) -> Self {
        self.cache = None;
        self
    }

    /// (hits, misses) of the feature cache, when there is one.
    pub fn cache_counts(&self) -> Option<(u64, u64)> {
        self.cache.as_ref().map(|c| c.counts())
    }

    /// The feature cache, as `name`, when a later run can share it (a ViT from a file).
    pub fn shared_cache(&self, name: String) -> Option<SharedFeatureCache> {
        SharedFeatureCache::of(name, self.cache.as_ref(), self.network.as_ref())
    }

    /// Replaces the ViT's random weights with a local copy of the public checkpoint.
    pub fn load_vit(mut self, source: WeightSource) -> Result<Self, WeightError> {
        self.vit = self.vit.load_pytorch_weights(source)?.no_grad();
        // features of the old weights must not be served
        self.cache = new_cache(self.cache_mib);
        Ok(self)
    }

    /// images (N, 3, h, w) in [-1, 1], token grid [gh, gw] -> (N, channels, gh, gw)
    pub fn forward(&self, images: Tensor<4>, [gh, gw]: [usize; 2]) -> Tensor<4> {
        let depth = self.vit.config().depth;
        let patches = frozen_vit_features(
            &self.vit,
            self.input_size,
            self.cache.as_deref(),
            images,
            &[depth],
        )
        .swap_remove(0);
        let up = bilinear(patches, [gh * self.stride, gw * self.stride]);
        sp_vision::conv_grad::conv2d(&self.down, up)
    }
}
