//! A frozen ViT's patch features of the encoder's images, shared by the two places a ViT serves
//! the stereo encoder (the DINOv2 feature branch and the ViT token trunk): pixels from the
//! policy's [-1, 1] to the normalisation the weights were trained with, resized bilinearly to the
//! ViT's square input, through the blocks without gradients, looked up in the feature cache when
//! there is one.

use std::sync::Arc;

use burn::prelude::*;
use burn::tensor::module::interpolate;
use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
use sp_vision::{Vit, VitConfig};

use super::PretrainedFile;
use super::feature_cache::FeatureCache;

/// Bilinear resampling to `size`, align_corners = False (torch's default).
pub(super) fn bilinear(x: Tensor<4>, size: [usize; 2]) -> Tensor<4> {
    interpolate(
        x,
        InterpolateOptions::new(InterpolateMode::Bilinear)
            .with_align_corners(false)
            .with_output_size(size),
    )
}

/// A cache of `mib` MiB, or none for 0.
pub(super) fn new_cache(mib: usize) -> Option<Arc<FeatureCache>> {
    (mib > 0).then(|| Arc::new(FeatureCache::new(mib)))
}

/// Raised whenever the code that computes the features changes (the ViT's forward, the resize,
/// how taps are joined), so files of the old code are not read.
const FEATURES_VERSION: u32 = 1;

/// What computes a frozen ViT's features, as its cache file records it: the weights file's
/// sha256, the input side, the blocks read and the ViT's shapes and pixel statistics. None for
/// random weights (only tests have them): no later run computes the same features.
pub(super) fn network_description(
    vit: &VitConfig,
    weights: Option<&PretrainedFile>,
    input_size: usize,
    taps: &[usize],
) -> Option<String> {
    let weights = weights?;
    let shapes = serde_json::to_string(vit).unwrap_or_else(|e| unreachable!("a ViT config serialises: {e}"));
    Some(format!(
        "{} sha256 {} at {input_size} px, blocks {taps:?}, {shapes}; features v{FEATURES_VERSION}, burn Flex f32",
        weights.backbone.name(),
        weights.sha256
    ))
}

/// images (N, 3, h, w) in [-1, 1] -> the patch features after each block of `taps` (see
/// [`Vit::forward_taps`]), each (N, d, s/p, s/p) for the input side s = `input_size`.
pub(super) fn frozen_vit_features(
    vit: &Vit,
    input_size: usize,
    cache: Option<&FeatureCache>,
    images: Tensor<4>,
    taps: &[usize],
) -> Vec<Tensor<4>> {
    let device = images.device();
    let stats = |v: [f32; 3]| Tensor::<1>::from_floats(v, &device).reshape([1, 3, 1, 1]);
    let pixels = vit.config().pixels;
    // [-1, 1] -> [0, 1] -> normalised as the ViT's weights were trained
    let x = ((images.detach() + 1.0) * 0.5 - stats(pixels.mean)) / stats(pixels.std);
    // The taps joined along channels, so one cache entry holds them all.
    let run = |x: Tensor<4>| {
        let maps = vit.forward_taps(bilinear(x, [input_size, input_size]), taps);
        Tensor::cat(maps, 1).detach()
    };
    let joined = match cache {
        Some(cache) => cache.features(x, run),
        None => run(x),
    };
    let d = vit.config().dim;
    let [n, _, gh, gw] = joined.dims();
    (0..taps.len())
        .map(|i| joined.clone().slice([0..n, i * d..(i + 1) * d, 0..gh, 0..gw]))
        .collect()
}
