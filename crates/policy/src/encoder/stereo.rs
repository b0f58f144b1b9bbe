//! The StereoPolicy encoder, per camera view: one ResNet18+FPN shared by the left and right
//! images, tokens at one FPN level, the Stereo Transformer, a 128-d vector per view.

use burn::prelude::*;
use rand::RngCore;
use sp_stereo::StereoTransformer;
use sp_vision::{Fpn, ResNet18};

use super::crop::{crop_frames, crop_offsets};
use super::{ObsEncoder, StereoEncoderConfig};
use crate::ViewFrames;

#[derive(Module, Debug)]
pub struct StereoViewEncoder {
    pub backbone: ResNet18,
    pub fpn: Fpn,
    pub transformer: StereoTransformer,
}

#[derive(Module, Debug)]
pub struct StereoEncoder {
    /// One encoder per camera view.
    pub views: Vec<StereoViewEncoder>,
    #[module(skip)]
    config: StereoEncoderConfig,
}

impl StereoEncoder {
    /// From a config that `EncoderConfig::validate` accepted.
    pub fn new(config: &StereoEncoderConfig, device: &Device) -> Self {
        let views = (0..config.images.views)
            .map(|_| StereoViewEncoder {
                backbone: config.backbone.init(device),
                fpn: Fpn::new(&config.backbone.stage_channels(), config.fpn_width, device),
                transformer: config
                    .transformer
                    .init(device)
                    .unwrap_or_else(|e| unreachable!("validated transformer config: {e}")),
            })
            .collect();
        Self {
            views,
            config: config.clone(),
        }
    }
}

impl ObsEncoder for StereoEncoder {
    fn encode(&self, views: &[ViewFrames], mut rng: Option<&mut (dyn RngCore + '_)>) -> Tensor<3> {
        let crop = self.config.images.crop_size;
        let level = self.config.token_level.index();
        let features = views
            .iter()
            .zip(&self.views)
            .map(|(frames, net)| {
                let [b, to, _, h, w] = frames.left.dims();
                let n = b * to;
                let right = frames.right.clone().unwrap_or_else(|| frames.left.clone());
                // One offset per sample, the same for its left and right image.
                let offsets = crop_offsets(
                    n,
                    [h, w],
                    crop,
                    rng.as_mut().map(|r| &mut **r as &mut dyn RngCore),
                );
                // (B, To, 3, H, W) -> (B*To, 3, h, w)
                let left = crop_frames(frames.left.clone(), &offsets, crop);
                let right = crop_frames(right, &offsets, crop);
                // Shared weights: left and right go through the backbone as one batch of 2N.
                let stages = net.backbone.forward(Tensor::cat(vec![left, right], 0));
                let tokens = net.fpn.forward_from(&stages, level).swap_remove(0);
                let [_, d, th, tw] = tokens.dims();
                let l = tokens.clone().slice([0..n, 0..d, 0..th, 0..tw]);
                let r = tokens.slice([n..2 * n, 0..d, 0..th, 0..tw]);
                // (B*To, out) -> (B, To, out)
                let z = net.transformer.forward(l, r);
                let out = z.dims()[1];
                z.reshape([b, to, out])
            })
            .collect();
        Tensor::cat(features, 2)
    }
}
