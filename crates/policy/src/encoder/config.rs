//! Encoder configurations and presets (`paper`, `cpu-small`).

use serde::{Deserialize, Serialize};
use sp_stereo::{Readout, StereoTransformerConfig};
use sp_vision::{NormKind, ResNet18Config};

use super::DinoFeaturesConfig;
use crate::PolicyError;

/// Named sizes of the image encoders.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EncoderPreset {
    /// The paper: ResNet18 (64 base channels), FPN 256, P2 tokens, d 256, 8 heads, 2 layers.
    Paper,
    /// A CPU-sized encoder: 16 base channels, FPN 64, P3 tokens, d 64, 4 heads, 2 layers.
    CpuSmall,
}

/// Which observation encoder a policy uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EncoderVariant {
    /// Proprioceptive state only (no images).
    StateOnly,
    /// StereoPolicy: shared backbone on left and right, Stereo Transformer per view.
    Stereo,
    /// The Diffusion Policy robomimic encoder on the left image of each view.
    Rgb,
    /// Left and right as two separate cameras through the RGB encoder; no fusion.
    MultiView,
}

/// The camera images an encoder expects, and its crop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageConfig {
    /// V: camera views (each a stereo pair for `stereo` and `multi-view`).
    pub views: usize,
    /// (H, W) of the images as recorded.
    pub image_size: [usize; 2],
    /// (h, w) of the random (train) / center (eval) crop: about 90% of the side.
    pub crop_size: [usize; 2],
}

impl ImageConfig {
    pub fn new(views: usize, image_size: [usize; 2]) -> Self {
        let crop = |s: usize| ((s as f64 * 0.9).round() as usize).max(1);
        Self {
            views,
            image_size,
            crop_size: [crop(image_size[0]), crop(image_size[1])],
        }
    }
}

/// FPN level the stereo tokens come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TokenLevel {
    /// Stride 4 (the paper).
    P2,
    /// Stride 8 (`coarse`).
    P3,
}

impl TokenLevel {
    pub fn index(self) -> usize {
        match self {
            Self::P2 => 0,
            Self::P3 => 1,
        }
    }

    pub fn stride(self) -> usize {
        4 << self.index()
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StereoEncoderConfig {
    pub images: ImageConfig,
    pub backbone: ResNet18Config,
    pub fpn_width: usize,
    pub token_level: TokenLevel,
    /// `in_channels` equals `fpn_width`; views with DINOv2 features add `dino.channels`.
    pub transformer: StereoTransformerConfig,
    /// Frozen DINOv2 features concatenated with the CNN's on external views.
    #[serde(default)]
    pub dino: Option<DinoFeaturesConfig>,
}

impl StereoEncoderConfig {
    /// The transformer of view `view`: its tokens carry the DINOv2 channels on external views.
    pub fn view_transformer(&self, view: usize) -> StereoTransformerConfig {
        let extra = self
            .dino
            .as_ref()
            .filter(|d| d.views.contains(&view))
            .map_or(0, |d| d.channels);
        StereoTransformerConfig {
            in_channels: self.fpn_width + extra,
            ..self.transformer.clone()
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RgbEncoderConfig {
    pub images: ImageConfig,
    pub backbone: ResNet18Config,
    /// K keypoints of the spatial softmax.
    pub keypoints: usize,
    /// Width of each camera's feature (Linear(2K, F) + ReLU).
    pub feature_dim: usize,
    /// Treat the right image of each view as one more camera (the Multi-View baseline).
    pub right_as_camera: bool,
}

/// A policy's observation encoder, validated into a module by `ObsEncoderModule::new`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "variant", rename_all = "kebab-case")]
pub enum EncoderConfig {
    StateOnly,
    Stereo(StereoEncoderConfig),
    Rgb(RgbEncoderConfig),
}

impl EncoderConfig {
    /// The encoder `variant` at size `preset` for `views` cameras of `image_size`. View 0 is the
    /// external camera (DINOv2 features in the `paper` stereo preset); later views are wrist
    /// cameras.
    pub fn preset(
        variant: EncoderVariant,
        preset: EncoderPreset,
        views: usize,
        image_size: [usize; 2],
    ) -> Self {
        let images = ImageConfig::new(views, image_size);
        let base_width = match preset {
            EncoderPreset::Paper => 64,
            EncoderPreset::CpuSmall => 16,
        };
        let backbone = ResNet18Config {
            norm: NormKind::Group,
            base_width,
        };
        match variant {
            EncoderVariant::StateOnly => Self::StateOnly,
            EncoderVariant::Stereo => {
                let (fpn_width, token_level, dim, heads) = match preset {
                    EncoderPreset::Paper => (256, TokenLevel::P2, 256, 8),
                    EncoderPreset::CpuSmall => (64, TokenLevel::P3, 64, 4),
                };
                Self::Stereo(StereoEncoderConfig {
                    images,
                    backbone,
                    fpn_width,
                    token_level,
                    transformer: StereoTransformerConfig {
                        dim,
                        heads,
                        readout: Readout::Cls,
                        absolute_positions: true,
                        ..StereoTransformerConfig::paper(fpn_width)
                    },
                    dino: (preset == EncoderPreset::Paper).then(|| DinoFeaturesConfig::paper(vec![0])),
                })
            }
            EncoderVariant::Rgb | EncoderVariant::MultiView => Self::Rgb(RgbEncoderConfig {
                images,
                backbone,
                keypoints: 32,
                feature_dim: 64,
                right_as_camera: variant == EncoderVariant::MultiView,
            }),
        }
    }

    /// The images this encoder reads, if any.
    pub fn images(&self) -> Option<&ImageConfig> {
        match self {
            Self::StateOnly => None,
            Self::Stereo(c) => Some(&c.images),
            Self::Rgb(c) => Some(&c.images),
        }
    }

    /// Whether every view must come with its right image (stereo pairs); monocular encoders
    /// read the left image only.
    pub fn needs_right_images(&self) -> bool {
        match self {
            Self::StateOnly => false,
            Self::Stereo(_) => true,
            Self::Rgb(c) => c.right_as_camera,
        }
    }

    /// Per-step feature width (all views, without the state).
    pub fn feature_dim(&self) -> usize {
        match self {
            Self::StateOnly => 0,
            Self::Stereo(c) => c.images.views * c.transformer.out_dim,
            Self::Rgb(c) => c.images.views * c.feature_dim * if c.right_as_camera { 2 } else { 1 },
        }
    }

    /// Tokens per image of the stereo encoder (h, w of its token grid).
    pub fn token_grid(&self) -> Option<[usize; 2]> {
        match self {
            Self::Stereo(c) => {
                let s = c.token_level.stride();
                Some([
                    c.images.crop_size[0].div_ceil(s),
                    c.images.crop_size[1].div_ceil(s),
                ])
            }
            _ => None,
        }
    }

    /// Refuses configurations that cannot run, naming the field.
    pub fn validate(&self) -> Result<(), PolicyError> {
        let bad = |field: &str, reason: String| PolicyError::Data {
            field: field.to_string(),
            reason,
        };
        if let Some(images) = self.images() {
            if images.views == 0 {
                return Err(bad("encoder.images.views", "must be at least 1".into()));
            }
            let [h, w] = images.image_size;
            let [ch, cw] = images.crop_size;
            if ch == 0 || cw == 0 || ch > h || cw > w {
                return Err(bad(
                    "encoder.images.crop_size",
                    format!(
                        "{:?} must fit inside image_size {:?}",
                        images.crop_size, images.image_size
                    ),
                ));
            }
            if ch < 32 || cw < 32 {
                return Err(bad(
                    "encoder.images.crop_size",
                    format!("{:?} is below the backbone's stride 32", images.crop_size),
                ));
            }
        }
        let backbone = match self {
            Self::StateOnly => return Ok(()),
            Self::Stereo(c) => {
                if c.transformer.in_channels != c.fpn_width {
                    return Err(bad(
                        "encoder.transformer.in_channels",
                        format!("must equal fpn_width {}", c.fpn_width),
                    ));
                }
                c.transformer
                    .validate()
                    .map_err(|e| bad("encoder.transformer", e))?;
                if let Some(dino) = &c.dino {
                    dino.vit.validate().map_err(|e| bad("encoder.dino.vit", e))?;
                    if let Some(v) = dino.views.iter().find(|&&v| v >= c.images.views) {
                        return Err(bad(
                            "encoder.dino.views",
                            format!("view {v} does not exist ({} views)", c.images.views),
                        ));
                    }
                    if dino.channels == 0 || dino.input_size < dino.vit.patch_size {
                        return Err(bad(
                            "encoder.dino",
                            "channels must be at least 1 and input_size at least one patch".into(),
                        ));
                    }
                }
                &c.backbone
            }
            Self::Rgb(c) => {
                if c.keypoints == 0 || c.feature_dim == 0 {
                    return Err(bad(
                        "encoder.keypoints",
                        "keypoints and feature_dim must be at least 1".into(),
                    ));
                }
                &c.backbone
            }
        };
        if backbone.base_width == 0 || !backbone.base_width.is_multiple_of(16) {
            return Err(bad(
                "encoder.backbone.base_width",
                format!("{} must be a positive multiple of 16", backbone.base_width),
            ));
        }
        Ok(())
    }
}
