//! The RGB-D baseline: per view, the robomimic RGB encoder on the left image and a second
//! network of the same kind on the left camera's depth, features concatenated.

use burn::prelude::*;

use super::crop::{Crop, crop_frames};
use super::{CameraEncoder, ObsEncoder, RgbdEncoderConfig};
use crate::ViewFrames;

#[derive(Module, Debug)]
pub struct RgbdViewEncoder {
    pub rgb: CameraEncoder,
    pub depth: CameraEncoder,
}

#[derive(Module, Debug)]
pub struct RgbdEncoder {
    /// One pair of networks per view.
    pub views: Vec<RgbdViewEncoder>,
    #[module(skip)]
    config: RgbdEncoderConfig,
}

impl RgbdEncoder {
    /// From a config that `EncoderConfig::validate` accepted.
    pub fn new(config: &RgbdEncoderConfig, device: &Device) -> Self {
        let views = (0..config.rgb.images.views)
            .map(|_| RgbdViewEncoder {
                rgb: CameraEncoder::init(&config.rgb, device),
                depth: CameraEncoder::init(&config.rgb, device),
            })
            .collect();
        Self {
            views,
            config: config.clone(),
        }
    }
}

/// Depth (B, To, H, W) in metres -> (B, To, 3, H, W) in [-1, 1]: d / max_depth clamped to
/// [0, 1], repeated to the 3 channels a ResNet stem takes.
pub fn depth_as_image(depth: Tensor<4>, max_depth_m: f64) -> Tensor<5> {
    let [b, to, h, w] = depth.dims();
    let unit = (depth / max_depth_m).clamp(0.0, 1.0) * 2.0 - 1.0;
    unit.reshape([b, to, 1, h, w]).repeat_dim(2, 3)
}

impl ObsEncoder for RgbdEncoder {
    fn encode(&self, views: &[ViewFrames], crop_mode: &mut Crop<'_>) -> Tensor<3> {
        let crop = self.config.rgb.images.crop_size;
        let f = self.config.rgb.feature_dim;
        let features = views
            .iter()
            .zip(&self.views)
            .map(|(frames, net)| {
                let [b, to, _, h, w] = frames.left.dims();
                let depth = frames
                    .depth
                    .clone()
                    .unwrap_or_else(|| unreachable!("the policy checks that every view has depth"));
                // The colour image and the depth of one sample share the crop: they are the
                // same camera's pixels.
                let offsets = crop_mode.offsets(b * to, [h, w], crop);
                let colour = net.rgb.forward(crop_frames(frames.left.clone(), &offsets, crop));
                let depth = depth_as_image(depth, self.config.max_depth_m);
                let depth = net.depth.forward(crop_frames(depth, &offsets, crop));
                // (B*To, F) ++ (B*To, F) -> (B, To, 2F)
                Tensor::cat(vec![colour, depth], 1).reshape([b, to, 2 * f])
            })
            .collect();
        Tensor::cat(features, 2)
    }
}
