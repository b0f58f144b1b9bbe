//! Pretrained backbones from local files: which networks, how a config changes to take one, and
//! the record a checkpoint keeps of the file it started from.
//!
//! `resnet18` is torchvision's ImageNet ResNet18 in place of the from-scratch CNN (standard
//! width, BatchNorm frozen at its statistics, ImageNet pixel normalisation; it trains on).
//! `edgenext-small` is timm's ImageNet EdgeNeXt-S in its place, in the stereo encoder (ImageNet
//! pixel normalisation; it trains on: it has LayerNorm only).
//! A ViT (DINOv2 S/14 and B/14, OpenCLIP ViT-B/16, SigLIP So400m/14) serves the stereo encoder
//! in one of two roles ([`VitRole`]): the frozen feature branch on the external view beside the
//! CNN (the paper's DINOv2 branch, which takes any of them, appendix A), or the token source in
//! place of the CNN (the paper's fig. 7 backbone comparison; [`super::vit_trunk`]).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sp_vision::{EdgeNextConfig, NormKind, ResNet18Config, VitConfig, VitLayout};
use sp_weights::{WeightSource, checkpoint_keys, file_sha256};

use super::{DinoFeaturesConfig, EncoderConfig, PixelNorm, VitTrunkConfig};
use crate::PolicyError;

/// The networks `--backbone` names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Backbone {
    Resnet18,
    EdgenextSmall,
    Dinov2Vits14,
    Dinov2Vitb14,
    OpenclipVitb16,
    SiglipSo400m14,
}

impl Backbone {
    pub const ALL: [Self; 6] = [
        Self::Resnet18,
        Self::EdgenextSmall,
        Self::Dinov2Vits14,
        Self::Dinov2Vitb14,
        Self::OpenclipVitb16,
        Self::SiglipSo400m14,
    ];

    /// Its name on the command line and in file names (`dinov2-vits14`).
    pub fn name(self) -> String {
        name(&self)
    }

    /// What it is in `role`, for tables (a CNN has no role).
    pub fn describe(self, role: VitRole) -> String {
        let vit = match self {
            Self::Resnet18 => return "ResNet18 ImageNet (torchvision) + FPN".into(),
            Self::EdgenextSmall => return "EdgeNeXt-S ImageNet (timm) + FPN".into(),
            Self::Dinov2Vits14 => "DINOv2 ViT-S/14",
            Self::Dinov2Vitb14 => "DINOv2 ViT-B/14",
            Self::OpenclipVitb16 => "OpenCLIP ViT-B/16",
            Self::SiglipSo400m14 => "SigLIP So400m/14",
        };
        match role {
            VitRole::Features => format!("+ frozen {vit} features"),
            VitRole::Tokens => format!("frozen {vit} blocks + FPN (no CNN)"),
        }
    }

    /// The ViT's shapes, for the ViTs.
    pub fn vit(self) -> Option<VitConfig> {
        match self {
            Self::Resnet18 | Self::EdgenextSmall => None,
            Self::Dinov2Vits14 => Some(VitConfig::dinov2_vits14()),
            Self::Dinov2Vitb14 => Some(VitConfig::dinov2_vitb14()),
            Self::OpenclipVitb16 => Some(VitConfig::openclip_vitb16()),
            Self::SiglipSo400m14 => Some(VitConfig::siglip_so400m14()),
        }
    }

    /// Side of the square image a ViT reads: 224 for DINOv2 (as the paper runs it; its grid is
    /// stored for 518) and OpenCLIP, SigLIP's 384.
    fn vit_input_size(self) -> usize {
        match self {
            Self::SiglipSo400m14 => 384,
            _ => 224,
        }
    }
}

/// What a ViT does in the stereo encoder.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VitRole {
    /// Frozen features on the external view, concatenated with the CNN's tokens (the paper's
    /// DINOv2 branch).
    #[default]
    Features,
    /// The 2D encoder of both images in place of the CNN: its blocks through the FPN to the
    /// token grid.
    Tokens,
}

impl VitRole {
    /// Its name on the command line (`features`, `tokens`).
    pub fn name(self) -> String {
        name(&self)
    }
}

/// The kebab-case name serde gives a unit variant (`resnet18`, `multi-view`).
fn name(value: &impl Serialize) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// `encoder`'s pretrained CNN as a fixed feature extractor (`--freeze-backbone`; see
/// `StereoEncoderConfig::freeze_backbone`); validation then asks for its file.
pub fn freeze_backbone(encoder: &mut EncoderConfig) -> Result<(), PolicyError> {
    match encoder {
        EncoderConfig::Stereo(c) => c.freeze_backbone = true,
        EncoderConfig::Rgb(c) => c.freeze_backbone = true,
        other => {
            return Err(PolicyError::config(
                "freeze_backbone",
                format!(
                    "`{}` has no pretrained CNN to freeze (`stereo`, `rgb` and `multi-view` have)",
                    name(&other.variant())
                ),
            ));
        }
    }
    Ok(())
}

/// A weights file a run started from: loaded when training starts (the trained weights live in
/// the checkpoint after that), its sha256 checked then and kept as the run's provenance.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PretrainedFile {
    pub backbone: Backbone,
    pub path: PathBuf,
    pub sha256: String,
}

impl PretrainedFile {
    fn new(backbone: Backbone, path: &Path) -> Result<Self, PolicyError> {
        Ok(Self {
            backbone,
            path: path.to_path_buf(),
            sha256: file_sha256(path).map_err(|e| PolicyError::config("backbone_weights", e.to_string()))?,
        })
    }

    /// The file, refused when it is no longer the one recorded.
    pub fn source(&self) -> Result<WeightSource, PolicyError> {
        let now =
            file_sha256(&self.path).map_err(|e| PolicyError::config("backbone_weights", e.to_string()))?;
        if now != self.sha256 {
            return Err(PolicyError::config(
                "backbone_weights",
                format!(
                    "{} has changed since the run recorded it (sha256 {} then, {now} now)",
                    self.path.display(),
                    self.sha256
                ),
            ));
        }
        Ok(WeightSource::file(&self.path))
    }
}

/// `encoder` changed to start from `backbone`'s weights in `path`, a ViT in `role` (see the
/// module doc; a CNN has no role); a ViT file's layout is read from its keys, and its sha256
/// recorded.
pub fn use_pretrained(
    encoder: &mut EncoderConfig,
    backbone: Backbone,
    path: &Path,
    role: VitRole,
) -> Result<(), PolicyError> {
    let file = PretrainedFile::new(backbone, path)?;
    let imagenet = PixelNorm::mean_std_of_unit_pixels(
        sp_vision::PixelStats::IMAGENET.mean,
        sp_vision::PixelStats::IMAGENET.std,
        0.0,
    );
    let resnet = ResNet18Config::standard(NormKind::FrozenBatch);
    match (backbone.vit(), encoder) {
        (None, EncoderConfig::Stereo(c)) => {
            // this CNN is the token source, in place of any other the recipe had
            c.vit_trunk = None;
            c.edgenext = None;
            match backbone {
                Backbone::EdgenextSmall => c.edgenext = Some(EdgeNextConfig::small()),
                _ => c.backbone = resnet,
            }
            c.pixel_norm = Some(imagenet);
            c.backbone_weights = Some(file);
        }
        (None, EncoderConfig::Rgb(c)) if backbone == Backbone::Resnet18 => {
            let cameras = c.images.views * if c.right_as_camera { 2 } else { 1 };
            c.backbone = resnet;
            c.pixel_norm = vec![imagenet; cameras];
            c.backbone_weights = Some(file);
        }
        (Some(mut vit), EncoderConfig::Stereo(c)) => {
            let keys = checkpoint_keys(&WeightSource::file(path))
                .map_err(|e| PolicyError::config("backbone_weights", e.to_string()))?;
            let layout = VitLayout::detect(&keys).ok_or_else(|| {
                PolicyError::config(
                    "backbone_weights",
                    format!("{} is not a ViT checkpoint of a known layout", path.display()),
                )
            })?;
            vit.position_resize = layout.position_resize();
            match role {
                VitRole::Features => {
                    let base = c.dino.take().unwrap_or_else(|| DinoFeaturesConfig {
                        channels: c.fpn_width,
                        ..DinoFeaturesConfig::paper(vec![0])
                    });
                    c.dino = Some(DinoFeaturesConfig {
                        vit,
                        input_size: backbone.vit_input_size(),
                        weights: Some(file),
                        ..base
                    });
                }
                VitRole::Tokens => {
                    // A DINOv2 branch the preset has (`paper`) stays, with its own weights.
                    c.backbone_weights = None;
                    c.pixel_norm = None;
                    c.edgenext = None;
                    c.vit_trunk = Some(VitTrunkConfig {
                        weights: Some(file),
                        ..VitTrunkConfig::new(vit, backbone.vit_input_size())
                    });
                }
            }
        }
        (_, other) => {
            return Err(PolicyError::config(
                "backbone",
                format!(
                    "{} weights go into the `stereo`{} encoder, not `{}`",
                    name(&backbone),
                    if backbone == Backbone::Resnet18 {
                        " or `rgb` / `multi-view`"
                    } else {
                        ""
                    },
                    name(&other.variant())
                ),
            ));
        }
    }
    Ok(())
}
