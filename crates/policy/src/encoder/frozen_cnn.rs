//! A frozen pretrained CNN's stages looked up in the feature cache (`freeze_backbone` with the
//! crop the whole image: every epoch shows the CNN the same images). One cache entry per image
//! holds its four stage maps flattened and joined, (sum_i C_i h_i w_i, 1, 1), split back into
//! C2..C5 on the way out; a hit is exactly what the network gave for those pixels.

use std::sync::Arc;

use burn::prelude::*;

use super::feature_cache::FeatureCache;
use super::frozen_vit::new_cache;
use super::{StereoEncoderConfig, dino::default_cache_mib};

/// Raised whenever the code that computes the cached stages changes (the CNNs' forward, how the
/// stages are joined), so files of the old code are not read.
const FEATURES_VERSION: u32 = 1;

/// The cache of a stereo view's CNN, when its stages can be cached: frozen, from a file, and
/// reading whole images; of `cnn_cache_mib` (4096 MiB unless set; 0 turns it off).
pub(super) fn cnn_cache(config: &StereoEncoderConfig) -> Option<Arc<FeatureCache>> {
    let whole_image = config.images.whole_image();
    let cached = config.freeze_backbone && whole_image && config.backbone_weights.is_some();
    let mib = config.cnn_cache_mib.unwrap_or_else(default_cache_mib);
    if cached { new_cache(mib) } else { None }
}

/// What computes the cached stages, as the cache file records it: the weights file's sha256,
/// the network's shapes and the pixel normalisation before it.
pub(super) fn network_description(config: &StereoEncoderConfig) -> Option<String> {
    let weights = config.backbone_weights.as_ref()?;
    let shapes = match &config.edgenext {
        Some(edgenext) => serde_json::to_string(edgenext),
        None => serde_json::to_string(&config.backbone),
    }
    .unwrap_or_else(|e| unreachable!("a CNN config serialises: {e}"));
    let norm = serde_json::to_string(&config.pixel_norm)
        .unwrap_or_else(|e| unreachable!("a pixel norm serialises: {e}"));
    Some(format!(
        "{} sha256 {}, frozen CNN stages C2..C5, {shapes}, pixels {norm}; features v{FEATURES_VERSION}, burn Flex f32",
        weights.backbone.name(),
        weights.sha256
    ))
}

/// images (N, 3, h, w) -> the stages `run` computes, each of `shapes[i]` (C, h_i, w_i), through
/// `cache`: only images it has not seen go through `run`.
pub(super) fn cached_stages(
    cache: &FeatureCache,
    images: Tensor<4>,
    shapes: [[usize; 3]; 4],
    run: impl Fn(Tensor<4>) -> Vec<Tensor<4>>,
) -> Vec<Tensor<4>> {
    let sizes = shapes.map(|[c, h, w]| c * h * w);
    let total: usize = sizes.iter().sum();
    let joined = cache.features(images.detach(), |x| {
        let n = x.dims()[0];
        let flat = run(x)
            .into_iter()
            .zip(sizes)
            .map(|(stage, size)| stage.detach().reshape([n, size]))
            .collect();
        Tensor::cat(flat, 1).reshape([n, total, 1, 1])
    });
    let n = joined.dims()[0];
    let flat: Tensor<2> = joined.reshape([n, total]);
    let mut start = 0;
    shapes
        .iter()
        .zip(sizes)
        .map(|(&[c, h, w], size)| {
            let stage = flat
                .clone()
                .slice([0..n, start..start + size])
                .reshape([n, c, h, w]);
            start += size;
            stage
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use burn::tensor::Distribution;

    use super::*;

    /// Four stages of different shapes go into one entry per image and come back as they were,
    /// from a miss and from a hit, for images in any order.
    #[test]
    fn the_stages_come_back_from_the_cache_as_the_network_gave_them() {
        let device = Device::flex();
        let shapes = [[2, 4, 5], [3, 2, 3], [4, 1, 2], [5, 1, 1]];
        let weights: Vec<Tensor<1>> = shapes
            .iter()
            .map(|&[c, h, w]| Tensor::random([c * h * w], Distribution::Uniform(-1.0, 1.0), &device))
            .collect();
        // a "network" whose stages depend on each image's mean
        let run = |x: Tensor<4>| -> Vec<Tensor<4>> {
            let n = x.dims()[0];
            let mean = x.mean_dim(1).mean_dim(2).mean_dim(3).reshape([n, 1]);
            (shapes.iter().zip(&weights))
                .map(|(&[c, h, w], wt)| {
                    (mean.clone() * wt.clone().reshape([1, c * h * w])).reshape([n, c, h, w])
                })
                .collect()
        };
        let images = Tensor::<4>::random([3, 3, 8, 8], Distribution::Uniform(-1.0, 1.0), &device);
        let cache = FeatureCache::new(16);
        let expected: Vec<Vec<f32>> = run(images.clone()).into_iter().map(sp_testing::values).collect();
        let missed: Vec<Vec<f32>> = cached_stages(&cache, images.clone(), shapes, run)
            .into_iter()
            .map(sp_testing::values)
            .collect();
        assert_eq!(cache.counts(), (0, 3));
        assert_eq!(missed, expected);
        // the same images in reverse order: all hits, in the order asked
        let reversed = images.flip([0]);
        let hit: Vec<Vec<f32>> = cached_stages(&cache, reversed.clone(), shapes, run)
            .into_iter()
            .map(sp_testing::values)
            .collect();
        assert_eq!(cache.counts(), (3, 3));
        let expected: Vec<Vec<f32>> = run(reversed).into_iter().map(sp_testing::values).collect();
        assert_eq!(hit, expected);
    }
}
