//! A ViT in place of the stereo encoder's CNN, the backbone axis of the paper's fig. 7 (OpenCLIP
//! ViT-B/16, SigLIP So400m/14, DINOv2 as the 2D encoder of both images).
//!
//! A ViT has one scale (a patch grid at stride p); the Stereo Transformer reads tokens at the
//! preset's FPN level. As DPT and Depth Anything read a plain ViT at several depths, the trunk
//! takes the normed patch features after four evenly spaced blocks (blocks 3, 6, 9, 12 of a
//! 12-block ViT, as DINOv2's `get_intermediate_layers(n=[2, 5, 8, 11], norm=True)` gives them) as
//! C2..C5, each brought to the grid the ResNet18's stage would have for the same crop (strides 4,
//! 8, 16, 32: ceil(h / s)): averaged over its cells where that grid is coarser than the patch
//! grid (adaptive average pooling, so every patch counts), bilinearly where it is finer. The
//! encoder's FPN (trainable) merges them top-down and its level is the token grid, so every
//! backbone feeds the same transformer at the same grid. Earlier blocks carry the finer, more
//! local features, the later ones the semantic ones, which is the order an FPN expects of its
//! stages (the maps themselves share one resolution: this is a pyramid of depths, not of
//! receptive fields as a CNN's).
//!
//! The ViT is frozen (its parameters never require gradients): fine-tuning ViT-B at 224 px is
//! out of reach of the CPU budgets here, and the paper freezes its DINOv2. With augmentation off
//! its features are cached per distinct image (see [`super::feature_cache`]).

use std::sync::Arc;

use burn::module::Module;
use burn::prelude::*;
use burn::tensor::module::adaptive_avg_pool2d;
use serde::{Deserialize, Serialize};
use sp_vision::{Vit, VitConfig};
use sp_weights::{WeightError, WeightSource};

use super::PretrainedFile;
use super::dino::default_cache_mib;
use super::feature_cache::{FeatureCache, SharedFeatureCache};
use super::frozen_vit::{bilinear, frozen_vit_features, network_description, new_cache};
use crate::PolicyError;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VitTrunkConfig {
    pub vit: VitConfig,
    /// Side of the square ViT input the images are resized to (224; 384 for SigLIP So400m).
    pub input_size: usize,
    /// The blocks whose outputs stand for C2..C5 (k: after the first k blocks), increasing.
    pub taps: [usize; 4],
    /// The file the ViT's weights come from (see [`super::pretrained`]); without one the ViT
    /// keeps random weights, which only tests want.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weights: Option<PretrainedFile>,
    /// Memory (MiB) for the ViT's features of every distinct image, when the crop is the whole
    /// image; 0 turns it off. Per view, and apart from the DINOv2 branch's own budget; an entry
    /// holds the four taps (4 d (s/p)^2 floats: 1.6 MB an image for ViT-S/14 at 224).
    #[serde(default = "default_cache_mib")]
    pub cache_mib: usize,
}

impl VitTrunkConfig {
    /// `vit` read at `input_size`, tapped after blocks depth/4, depth/2, 3 depth/4 and depth.
    pub fn new(vit: VitConfig, input_size: usize) -> Self {
        let depth = vit.depth;
        Self {
            taps: [1, 2, 3, 4].map(|q| (q * depth / 4).max(q)),
            vit,
            input_size,
            weights: None,
            cache_mib: default_cache_mib(),
        }
    }

    /// Refuses a trunk that cannot run, naming the field.
    pub fn validate(&self) -> Result<(), PolicyError> {
        self.vit.validate()?;
        let depth = self.vit.depth;
        if self.taps[0] < 1 || self.taps[3] > depth || self.taps.windows(2).any(|w| w[0] >= w[1]) {
            return Err(PolicyError::config(
                "encoder.vit_trunk.taps",
                format!(
                    "{:?} must be four increasing blocks within 1..={depth} (the ViT's depth)",
                    self.taps
                ),
            ));
        }
        if self.input_size < self.vit.patch_size {
            return Err(PolicyError::config(
                "encoder.vit_trunk.input_size",
                format!(
                    "{} is below one patch ({} px)",
                    self.input_size, self.vit.patch_size
                ),
            ));
        }
        Ok(())
    }

    /// Channels of each stage: the ViT's width.
    pub fn stage_channels(&self) -> [usize; 4] {
        [self.vit.dim; 4]
    }
}

#[derive(Module, Debug)]
pub struct VitTrunk {
    /// Frozen: its parameters never require gradients.
    pub vit: Vit,
    #[module(skip)]
    input_size: usize,
    #[module(skip)]
    taps: [usize; 4],
    #[module(skip)]
    cache: Option<Arc<FeatureCache>>,
    #[module(skip)]
    cache_mib: usize,
    /// What computes the cached features (see [`super::frozen_vit::network_description`]).
    #[module(skip)]
    network: Option<String>,
}

impl VitTrunk {
    /// From a validated config; `cached`: the encoder's crop is the whole image.
    pub fn new(
        config: &VitTrunkConfig,
        cached: bool,
        device: &Device,
    ) -> Result<Self, sp_vision::VisionError> {
        let cache_mib = if cached { config.cache_mib } else { 0 };
        Ok(Self {
            vit: config.vit.init(device)?.no_grad(),
            input_size: config.input_size,
            taps: config.taps,
            cache: new_cache(cache_mib),
            cache_mib,
            network: network_description(
                &config.vit,
                config.weights.as_ref(),
                config.input_size,
                &config.taps,
            ),
        })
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

    /// Without its feature cache (acting: every frame is new, so entries would only fill memory).
    pub fn without_cache(mut self) -> Self {
        self.cache = None;
        self
    }

    /// (hits, misses) of the feature cache, when there is one.
    pub fn cache_counts(&self) -> Option<(u64, u64)> {
        self.cache.as_ref().map(|c| c.counts())
    }

    /// images (N, 3, h, w) in [-1, 1] -> [C2..C5], C_i (N, d, ceil(h / s_i), ceil(w / s_i)) for
    /// s = 4, 8, 16, 32: the ResNet18's stage grids (pooled where coarser than the patch grid,
    /// bilinear where finer).
    pub fn forward(&self, images: Tensor<4>) -> Vec<Tensor<4>> {
        let [_, _, h, w] = images.dims();
        let maps = frozen_vit_features(
            &self.vit,
            self.input_size,
            self.cache.as_deref(),
            images,
            &self.taps,
        );
        maps.into_iter()
            .zip([4, 8, 16, 32])
            .map(|(map, s)| {
                let size = [h.div_ceil(s), w.div_ceil(s)];
                let [_, _, gh, gw] = map.dims();
                if size[0] <= gh && size[1] <= gw {
                    adaptive_avg_pool2d(map, size)
                } else {
                    bilinear(map, size)
                }
            })
            .collect()
    }
}
