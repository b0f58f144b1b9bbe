//! Loading a PyTorch state dict of the reference `ConditionalUnet1D` (safetensors).
//!
//! PyTorch keys such as `down_modules.0.1.blocks.0.block.1.weight` map to our field names
//! (`down_modules.0.res2.block1.norm.gamma`); Linear weights are transposed by burn-store's
//! PyTorch adapter. Every key must be used and every parameter filled, or loading fails with
//! the keys named.

use std::path::Path;

use burn::store::{KeyRemapper, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};

use super::ConditionalUnet1D;
use crate::DiffusionError;

/// Regex rewrites from the reference's state-dict keys to this crate's module paths,
/// applied in order.
const KEY_RULES: &[(&str, &str)] = &[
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

/// Where reference weights come from.
#[derive(Debug, Clone)]
pub enum StateDictSource<'a> {
    File(&'a Path),
    Bytes(Vec<u8>),
}

impl ConditionalUnet1D {
    /// Replaces every parameter with the reference state dict's (shapes checked).
    pub fn load_reference_state_dict(mut self, source: StateDictSource<'_>) -> Result<Self, DiffusionError> {
        let origin = match &source {
            StateDictSource::File(path) => path.display().to_string(),
            StateDictSource::Bytes(_) => "<bytes>".to_string(),
        };
        let fail = |reason: String| DiffusionError::Checkpoint {
            origin: origin.clone(),
            reason,
        };
        let remapper = KEY_RULES
            .iter()
            .try_fold(KeyRemapper::new(), |r, (from, to)| r.add_pattern(*from, *to))
            .map_err(|e| fail(format!("bad key rule: {e}")))?;
        let store = match source {
            StateDictSource::File(path) => SafetensorsStore::from_file(path),
            StateDictSource::Bytes(bytes) => SafetensorsStore::from_bytes(Some(bytes)),
        };
        let mut store = store
            .with_from_adapter(PyTorchToBurnAdapter)
            .remap(remapper)
            .allow_partial(true)
            .validate(true);
        let result = self.load_from(&mut store).map_err(|e| fail(e.to_string()))?;
        if let Some(error) = result.errors.first() {
            return Err(fail(error.to_string()));
        }
        if !result.missing.is_empty() {
            let keys: Vec<&str> = result.missing.iter().map(|(path, _)| path.as_str()).collect();
            return Err(fail(format!("missing keys for {}", keys.join(", "))));
        }
        if !result.unused.is_empty() {
            return Err(fail(format!("unexpected keys {}", result.unused.join(", "))));
        }
        Ok(self)
    }
}
