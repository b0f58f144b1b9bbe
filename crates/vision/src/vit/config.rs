//! The shapes and variants of the pretrained Vision Transformers we read: DINOv2, OpenCLIP's
//! image tower and SigLIP's vision model differ in a few switches, not in kind.

use serde::{Deserialize, Serialize};

use crate::VisionError;

/// The MLP's activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VitActivation {
    /// erf GELU (DINOv2, OpenCLIP's LAION models).
    Gelu,
    /// GELU's tanh approximation (`gelu_pytorch_tanh`: SigLIP).
    GeluTanh,
    /// x * sigmoid(1.702 x) (OpenAI's CLIP weights).
    QuickGelu,
}

/// How stored position embeddings are brought to another patch grid (both bicubic,
/// align_corners = False, no antialias).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PositionResize {
    /// `scale_factor = (out + offset) / in` (facebookresearch/dinov2's hub models: offset 0.1).
    ScaleOffset(f64),
    /// `size = out` (Hugging Face's `interpolate_pos_encoding`).
    ToSize,
}

/// Per-channel pixel normalisation the weights were trained with, on [0, 1] RGB.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PixelStats {
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

impl PixelStats {
    pub const IMAGENET: Self = Self {
        mean: [0.485, 0.456, 0.406],
        std: [0.229, 0.224, 0.225],
    };
    /// open_clip's OPENAI_DATASET_MEAN / STD, as written there.
    #[allow(clippy::excessive_precision)]
    pub const CLIP: Self = Self {
        mean: [0.481_454_66, 0.457_827_5, 0.408_210_73],
        std: [0.268_629_54, 0.261_302_58, 0.275_777_1],
    };
    /// SigLIP: [0, 1] -> [-1, 1].
    pub const HALF: Self = Self {
        mean: [0.5; 3],
        std: [0.5; 3],
    };
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VitConfig {
    pub patch_size: usize,
    /// Token width (384 for ViT-S).
    pub dim: usize,
    pub depth: usize,
    pub heads: usize,
    /// Hidden width of each block's MLP.
    pub mlp_hidden: usize,
    /// Side of the position-embedding grid stored in the checkpoint (37 = 518 / 14).
    pub position_grid: usize,
    /// A learned CLS token before the patches (not in SigLIP).
    pub class_token: bool,
    /// LayerScale after attention and MLP (DINOv2).
    pub layer_scale: bool,
    /// A LayerNorm before the blocks (`ln_pre`: CLIP).
    pub norm_pre: bool,
    /// Whether the patch projection has a bias (not in CLIP's `conv1`).
    pub patch_bias: bool,
    pub activation: VitActivation,
    pub norm_eps: f64,
    pub position_resize: PositionResize,
    pub pixels: PixelStats,
}

impl VitConfig {
    fn dinov2(dim: usize, heads: usize) -> Self {
        Self {
            patch_size: 14,
            dim,
            depth: 12,
            heads,
            mlp_hidden: 4 * dim,
            position_grid: 37,
            class_token: true,
            layer_scale: true,
            norm_pre: false,
            patch_bias: true,
            activation: VitActivation::Gelu,
            norm_eps: 1e-6,
            position_resize: PositionResize::ScaleOffset(0.1),
            pixels: PixelStats::IMAGENET,
        }
    }

    /// DINOv2 ViT-S/14 (`dinov2_vits14`, 22M parameters).
    pub fn dinov2_vits14() -> Self {
        Self::dinov2(384, 6)
    }

    /// DINOv2 ViT-B/14 (`dinov2_vitb14`, 86M parameters).
    pub fn dinov2_vitb14() -> Self {
        Self::dinov2(768, 12)
    }

    /// OpenCLIP's ViT-B/16 image tower (224 px, 14 x 14 patches) with LAION weights (erf GELU).
    /// OpenAI's CLIP weights have the same keys but were trained with QuickGELU: set
    /// `activation` to [`VitActivation::QuickGelu`] for them (a file cannot tell which it is).
    pub fn openclip_vitb16() -> Self {
        Self {
            patch_size: 16,
            dim: 768,
            depth: 12,
            heads: 12,
            mlp_hidden: 3072,
            position_grid: 14,
            class_token: true,
            layer_scale: false,
            norm_pre: true,
            patch_bias: false,
            activation: VitActivation::Gelu,
            norm_eps: 1e-5,
            position_resize: PositionResize::ToSize,
            pixels: PixelStats::CLIP,
        }
    }

    /// SigLIP So400m/14 vision model at 384 px (`siglip-so400m-patch14-384`, 27 x 27 patches).
    pub fn siglip_so400m14() -> Self {
        Self {
            patch_size: 14,
            dim: 1152,
            depth: 27,
            heads: 16,
            mlp_hidden: 4304,
            position_grid: 27,
            class_token: false,
            layer_scale: false,
            norm_pre: false,
            patch_bias: true,
            activation: VitActivation::GeluTanh,
            norm_eps: 1e-6,
            position_resize: PositionResize::ToSize,
            pixels: PixelStats::HALF,
        }
    }

    /// Positions stored: the grid, plus one for the CLS token.
    pub fn positions(&self) -> usize {
        self.position_grid * self.position_grid + usize::from(self.class_token)
    }

    pub fn validate(&self) -> Result<(), VisionError> {
        if self.heads == 0 || !self.dim.is_multiple_of(self.heads) {
            return Err(VisionError::config(
                "dim",
                format!("{} is not divisible by `heads` {}", self.dim, self.heads),
            ));
        }
        for (field, value) in [
            ("patch_size", self.patch_size),
            ("depth", self.depth),
            ("mlp_hidden", self.mlp_hidden),
            ("position_grid", self.position_grid),
        ] {
            if value == 0 {
                return Err(VisionError::config(field, "must be at least 1"));
            }
        }
        if self.norm_eps.is_nan() || self.norm_eps <= 0.0 {
            return Err(VisionError::config(
                "norm_eps",
                format!("{} is not positive", self.norm_eps),
            ));
        }
        Ok(())
    }
}
