//! The Diffusion Policy robomimic image encoder: per camera ResNet18-GN -> SpatialSoftmax(K) ->
//! Linear(2K, F) -> ReLU. The RGB baseline reads the left image of each view; the Multi-View
//! baseline also reads the right image as a separate camera with its own network.

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use sp_vision::{ResNet18, SpatialSoftmax};

use super::crop::{Crop, crop_frames};
use super::{ObsEncoder, RgbEncoderConfig, frozen_if};
use crate::{PolicyError, ViewFrames};

#[derive(Module, Debug)]
pub struct CameraEncoder {
    pub backbone: ResNet18,
    pub pool: SpatialSoftmax,
    pub linear: Linear,
}

impl CameraEncoder {
    /// ResNet18 -> SpatialSoftmax(K) -> Linear(2K, F) of `config`'s sizes.
    pub fn init(config: &RgbEncoderConfig, device: &Device) -> Self {
        Self {
            backbone: frozen_if(config.backbone.init(device), config.freeze_backbone),
            pool: SpatialSoftmax::new(config.backbone.stage_channels()[3], config.keypoints, device),
            linear: LinearConfig::new(2 * config.keypoints, config.feature_dim).init(device),
        }
    }

    /// Its backbone's frozen BatchNorms folded, for inference.
    pub fn fold_batch_norm(self) -> Self {
        Self {
            backbone: self.backbone.fold_batch_norm(),
            ..self
        }
    }

    /// images (N, 3, h, w) -> (N, F)
    pub fn forward(&self, images: Tensor<4>) -> Tensor<2> {
        let [_, _, _, c5] = self.backbone.forward(images);
        relu(self.linear.forward(self.pool.forward(c5)))
    }
}

#[derive(Module, Debug)]
pub struct RgbEncoder {
    /// One network per camera: view-major, left (then right with `right_as_camera`).
    pub cameras: Vec<CameraEncoder>,
    #[module(skip)]
    config: RgbEncoderConfig,
}

impl RgbEncoder {
    /// Loads the pretrained backbone file the config names into every camera's backbone.
    pub fn load_pretrained(mut self) -> Result<Self, PolicyError> {
        let Some(file) = &self.config.backbone_weights else {
            return Ok(self);
        };
        let source = file.source()?;
        let freeze = self.config.freeze_backbone;
        self.cameras = std::mem::take(&mut self.cameras)
            .into_iter()
            .map(|mut camera| {
                let loaded = (camera.backbone.load_torchvision_weights(source.clone()))
                    .map_err(|e| PolicyError::config("backbone_weights", e.to_string()))?;
                camera.backbone = frozen_if(loaded, freeze);
                Ok(camera)
            })
            .collect::<Result<_, PolicyError>>()?;
        Ok(self)
    }

    /// From a config that `EncoderConfig::validate` accepted.
    pub fn new(config: &RgbEncoderConfig, device: &Device) -> Self {
        let per_view = if config.right_as_camera { 2 } else { 1 };
        let cameras = (0..config.images.views * per_view)
            .map(|_| CameraEncoder::init(config, device))
            .collect();
        Self {
            cameras,
            config: config.clone(),
        }
    }
}

impl ObsEncoder for RgbEncoder {
    fn encode(&self, views: &[ViewFrames], crop_mode: &mut Crop<'_>) -> Tensor<3> {
        let crop = self.config.images.crop_size;
        let mut images = Vec::new();
        for frames in views {
            images.push(frames.left.clone());
            if self.config.right_as_camera {
                images.push(frames.right.clone().unwrap_or_else(|| frames.left.clone()));
            }
        }
        let features = images
            .into_iter()
            .zip(&self.cameras)
            .enumerate()
            .map(|(camera, (image, net))| {
                let [b, to, _, h, w] = image.dims();
                let n = b * to;
                // Cameras are cropped independently, as in the reference.
                let offsets = crop_mode.offsets(n, [h, w], crop);
                // (B, To, 3, H, W) -> (B*To, 3, h, w) -> (B*To, F) -> (B, To, F)
                let mut pixels = crop_frames(image, &offsets, crop);
                if let Some(norm) = self.config.pixel_norm.get(camera) {
                    pixels = norm.apply(pixels);
                }
                net.forward(pixels).reshape([b, to, self.config.feature_dim])
            })
            .collect();
        Tensor::cat(features, 2)
    }
}
