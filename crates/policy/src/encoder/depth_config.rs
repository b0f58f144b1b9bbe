//! Configurations of the encoders that read depth: the RGB-D baselines (RGBD-DP, RGBD-3DDA) and
//! the point-cloud baselines (PCD-PointNet, PCD-DP3) of the paper's comparison.

use serde::{Deserialize, Serialize};
use sp_data::point_cloud::{Bounds, PinholeCamera};
use sp_vision::{PointNetConfig, ResNet18Config};

use super::{ImageConfig, RgbEncoderConfig, TokenLevel};

/// RGB-D: per view, the RGB encoder on the left image and a second network of the same kind
/// (ResNet18-GN, spatial softmax, Linear + ReLU) on the left camera's depth; the two features
/// are concatenated (2 F per view).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RgbdEncoderConfig {
    /// The colour branch (`right_as_camera` false); the depth branch has the same sizes.
    pub rgb: RgbEncoderConfig,
    /// Depth enters the network as d / max_depth_m clamped to [0, 1], mapped to [-1, 1] and
    /// repeated to 3 channels; no return (0) reads as at the camera.
    pub max_depth_m: f64,
}

/// A camera whose depth is fused into the point cloud.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ViewCamera {
    /// Index of the view whose left camera this is.
    pub view: usize,
    pub camera: PinholeCamera,
}

/// Point-cloud baselines: the left depth of every calibrated view back-projected to the world,
/// fused, cropped to `bounds`, farthest-point sampled to `points`, through a PointNet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointCloudEncoderConfig {
    /// The views of the data (crop unused: clouds are not cropped as images are).
    pub images: ImageConfig,
    /// The fused cameras, from the dataset's calibration: views fixed in the world (a wrist
    /// camera moves and is left out). Filled by `train` from the dataset it trains on.
    pub cameras: Vec<ViewCamera>,
    /// The workspace the cloud is cropped to (world frame, metres).
    pub bounds: Bounds,
    /// N: points per cloud; a cloud with fewer after the crop repeats its points (the max-pool
    /// reads a repeated point as one), an empty one is all zeros.
    pub points: usize,
    /// `in_channels` 6 reads xyz + rgb, 3 reads xyz.
    pub net: PointNetConfig,
}

impl PointCloudEncoderConfig {
    /// Whether the cloud carries colour.
    pub fn colour(&self) -> bool {
        self.net.in_channels == 6
    }
}

/// RGBD-3DDA, the paper's stand-in for 3D Diffuser Actor (its appendix): ResNet18+FPN features of
/// each calibrated view at one level, each token lifted to the world point its centre pixel's
/// depth gives, an MLP over (feature, xyz) and a max-pool over every token of every view with a
/// return, in place of 3D Diffuser Actor's relative-attention transformer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rgbd3ddaEncoderConfig {
    /// The views of the data (crop unused: lifting needs the camera's own pixel coordinates).
    pub images: ImageConfig,
    pub backbone: ResNet18Config,
    pub fpn_width: usize,
    pub token_level: TokenLevel,
    /// The lifted cameras, from the dataset's calibration (filled by `train`, as for clouds).
    pub cameras: Vec<ViewCamera>,
    /// Widths of the MLP over (feature, xyz) (GELU after each).
    pub mlp: Vec<usize>,
    /// Width of the pooled feature's projection.
    pub out_dim: usize,
}
