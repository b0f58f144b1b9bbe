//! Loading a PyTorch state dict of the reference `ConditionalUnet1D` (safetensors).
//!
//! PyTorch keys such as `down_modules.0.1.blocks.0.block.1.weight` map to our field names
//! (`down_modules.0.res2.block1.norm.gamma`); `sp_weights` does the loading and checking.

use sp_weights::{KeyMap, WeightSource, load_pytorch_weights};

use super::ConditionalUnet1D;
use crate::DiffusionError;

/// Regex rewrites from the reference's state-dict keys to this crate's module paths,
/// applied in order (Diffusion Policy's own key names: its checkpoints' `model.*`).
pub const REFERENCE_KEY_RULES: &[(&str, &str)] = &[
    (
        r"^diffusion_step_encoder\.1\.",
        "diffusion_step_encoder.linear_in.",
    ),
    (
        r"^diffusion_step_encoder\.3\.",
        "diffusion_step_encoder.linear_out.",
    ),
    (r"^(down_modules|up_modules)\.(\d+)\.0\.", "$1.$2.res1."),
    (r"^(down_modules|up_modules)\.(\d+)\.1\.", "$1.$2.res2."),
    (r"^down_modules\.(\d+)\.2\.conv\.", "down_modules.$1.downsample."),
    (r"^up_modules\.(\d+)\.2\.conv\.", "up_modules.$1.upsample."),
    (r"\.blocks\.0\.block\.0\.", ".block1.conv."),
    (r"\.blocks\.0\.block\.1\.", ".block1.norm."),
    (r"\.blocks\.1\.block\.0\.", ".block2.conv."),
    (r"\.blocks\.1\.block\.1\.", ".block2.norm."),
    (r"\.cond_encoder\.1\.", ".cond_encoder."),
    (r"^final_conv\.0\.block\.0\.", "final_block.conv."),
    (r"^final_conv\.0\.block\.1\.", "final_block.norm."),
    (r"^final_conv\.1\.", "final_conv."),
];

impl ConditionalUnet1D {
    /// Replaces every parameter with the reference state dict's (shapes checked).
    pub fn load_reference_state_dict(self, source: WeightSource) -> Result<Self, DiffusionError> {
        let keys = KeyMap {
            rules: REFERENCE_KEY_RULES,
            ..KeyMap::IDENTITY
        };
        Ok(load_pytorch_weights(self, source, keys)?)
    }
}
