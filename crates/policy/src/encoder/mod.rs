//! Observation encoders: each turns the camera views of a batch into per-step features
//! (B, To, F); the policy appends the state and flattens the To steps into the UNet condition.

mod config;
pub mod crop;
mod depth_config;
mod dino;
pub mod feature_cache;
mod feature_cache_file;
mod frozen_cnn;
mod frozen_vit;
mod pixel_norm;
mod point_cloud;
mod pretrained;
mod rgb;
mod rgbd;
mod rgbd_3dda;
mod stereo;
mod vit_trunk;

pub use config::{
    EncoderConfig, EncoderVariant, ImageConfig, KeypointStage, RgbEncoderConfig, StereoEncoderConfig,
    TokenLevel,
};
pub use crop::Crop;
pub use depth_config::{PointCloudEncoderConfig, Rgbd3ddaEncoderConfig, RgbdEncoderConfig, ViewCamera};
pub use dino::{DinoFeatures, DinoFeaturesConfig};
pub use pixel_norm::PixelNorm;
pub use point_cloud::PointCloudEncoder;
pub use pretrained::{Backbone, PretrainedFile, VitRole, freeze_backbone, use_pretrained};
pub use rgb::{CameraEncoder, RgbEncoder};
pub use rgbd::{RgbdEncoder, RgbdViewEncoder};
pub use rgbd_3dda::{LiftedTokenHead, Rgbd3ddaEncoder, lift_tokens};
pub use stereo::{StereoEncoder, StereoViewEncoder};
pub use vit_trunk::{VitTrunk, VitTrunkConfig};

use burn::prelude::*;

use crate::{PolicyError, ViewFrames};

/// `module` with no parameter requiring a gradient when `freeze`.
fn frozen_if<M: Module>(module: M, freeze: bool) -> M {
    if freeze { module.no_grad() } else { module }
}

/// Camera views -> per-step features.
pub trait ObsEncoder {
    /// views (V of (B, To, 3, H, W)) -> (B, To, F), each image cropped as `crop` says. Shapes
    /// are checked by the policy before this is called.
    fn encode(&self, views: &[ViewFrames], crop: &mut Crop<'_>) -> Tensor<3>;
}

/// The encoder a configuration names (one factory for every variant).
// One per policy, built once: the size of its largest variant costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum ObsEncoderModule {
    Stereo(StereoEncoder),
    Rgb(RgbEncoder),
    Rgbd(RgbdEncoder),
    Rgbd3dda(Rgbd3ddaEncoder),
    PointCloud(PointCloudEncoder),
}

impl ObsEncoderModule {
    /// The frozen networks' feature caches a later run can share (stereo encoders with a ViT
    /// from a file; none otherwise).
    pub fn shared_feature_caches(&self) -> Vec<feature_cache::SharedFeatureCache> {
        match self {
            Self::Stereo(e) => e.shared_feature_caches(),
            _ => Vec::new(),
        }
    }

    /// The encoder with the pretrained files its config names loaded (a no-op for encoders
    /// without any).
    pub fn load_pretrained(self) -> Result<Self, PolicyError> {
        Ok(match self {
            Self::Stereo(e) => Self::Stereo(e.load_pretrained()?),
            Self::Rgb(e) => Self::Rgb(e.load_pretrained()?),
            other => other,
        })
    }

    /// Without the frozen networks' feature caches (for acting, where every frame is new).
    pub fn without_feature_caches(self) -> Self {
        match self {
            Self::Stereo(e) => Self::Stereo(e.without_feature_caches()),
            other => other,
        }
    }

    /// Every ResNet18 with its frozen BatchNorms folded into its convolutions
    /// ([`sp_vision::ResNet18::fold_batch_norm`]), for inference.
    pub fn fold_batch_norm(self) -> Self {
        let cameras = |c: Vec<CameraEncoder>| c.into_iter().map(CameraEncoder::fold_batch_norm).collect();
        match self {
            Self::Stereo(mut e) => {
                for view in &mut e.views {
                    view.backbone = view.backbone.take().map(sp_vision::ResNet18::fold_batch_norm);
                }
                Self::Stereo(e)
            }
            Self::Rgb(mut e) => {
                e.cameras = cameras(std::mem::take(&mut e.cameras));
                Self::Rgb(e)
            }
            Self::Rgbd(mut e) => {
                e.views = std::mem::take(&mut e.views)
                    .into_iter()
                    .map(|v| RgbdViewEncoder {
                        rgb: v.rgb.fold_batch_norm(),
                        depth: v.depth.fold_batch_norm(),
                    })
                    .collect();
                Self::Rgbd(e)
            }
            Self::Rgbd3dda(mut e) => {
                e.backbones = std::mem::take(&mut e.backbones)
                    .into_iter()
                    .map(sp_vision::ResNet18::fold_batch_norm)
                    .collect();
                Self::Rgbd3dda(e)
            }
            Self::PointCloud(e) => Self::PointCloud(e),
        }
    }

    /// None for `state-only`, which has no image encoder.
    pub fn new(config: &EncoderConfig, device: &Device) -> Result<Option<Self>, PolicyError> {
        config.validate()?;
        Ok(match config {
            EncoderConfig::StateOnly => None,
            EncoderConfig::Stereo(c) => Some(Self::Stereo(StereoEncoder::new(c, device))),
            EncoderConfig::Rgb(c) => Some(Self::Rgb(RgbEncoder::new(c, device))),
            EncoderConfig::Rgbd(c) => Some(Self::Rgbd(RgbdEncoder::new(c, device))),
            EncoderConfig::Rgbd3dda(c) => Some(Self::Rgbd3dda(Rgbd3ddaEncoder::new(c, device))),
            EncoderConfig::PcdPointnet(c) | EncoderConfig::PcdDp3(c) => {
                Some(Self::PointCloud(PointCloudEncoder::new(c, device)))
            }
        })
    }
}

impl ObsEncoder for ObsEncoderModule {
    fn encode(&self, views: &[ViewFrames], crop: &mut Crop<'_>) -> Tensor<3> {
        match self {
            Self::Stereo(e) => e.encode(views, crop),
            Self::Rgb(e) => e.encode(views, crop),
            Self::Rgbd(e) => e.encode(views, crop),
            Self::Rgbd3dda(e) => e.encode(views, crop),
            Self::PointCloud(e) => e.encode(views, crop),
        }
    }
}
