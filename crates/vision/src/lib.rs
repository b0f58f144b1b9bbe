//! Image encoders of the observation encoders.
//!
//! - [`ResNet18`]: torchvision's ResNet18 (7x7/2 stem, 3x3/2 max-pool, four stages of two
//!   basic blocks), with GroupNorm(C/16) for training from scratch or frozen BatchNorm for
//!   pretrained weights; returns the stage outputs C2..C5 (strides 4..32).
//! - [`EdgeNext`]: timm's EdgeNeXt (EdgeNeXt-S: convolution and split depthwise transposed
//!   attention stages), returning its four stage outputs (strides 4..32).
//! - [`Fpn`]: torchvision's FeaturePyramidNetwork over C2..C5 -> P2..P5 of one width.
//! - [`SpatialSoftmax`]: robomimic's keypoint pooling, (B, C, H, W) -> (B, 2K).
//! - [`Vit`]: the pretrained Vision Transformers (DINOv2 ViT-S/14 and B/14, OpenCLIP ViT-B/16,
//!   SigLIP So400m/14), frozen patch features from a local checkpoint in its publisher's layout.
//! - [`PointNet`]: the point-cloud encoders of the PCD-PointNet and DP3 baselines,
//!   (B, N, C) -> (B, out).
//!
//! - [`attention::scaled_dot_product`]: the attention product of every attention layer.
//!
//! Field names are torchvision's, so its state dicts load with few remappings.

pub mod attention;
pub mod conv_grad;
pub mod edgenext;
pub mod error;
pub mod fpn;
pub mod norm;
pub mod point_net;
pub mod resnet;
pub mod spatial_softmax;
pub mod vit;

pub use edgenext::{EdgeNext, EdgeNextConfig};
pub use error::VisionError;
pub use fpn::Fpn;
pub use norm::{FrozenBatchNorm2d, Norm2d, NormKind, fold_batch_norm};
pub use point_net::{PointMlpStyle, PointNet, PointNetConfig};
pub use resnet::{ResNet18, ResNet18Config};
pub use spatial_softmax::SpatialSoftmax;
pub use vit::{PixelStats, Vit, VitConfig, VitLayout};
