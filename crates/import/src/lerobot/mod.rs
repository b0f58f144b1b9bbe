//! A LeRobot `DiffusionPolicy` saved by `save_pretrained` (LeRobot 0.4: `config.json`,
//! `model.safetensors`, `policy_preprocessor.json` / `policy_postprocessor.json` and their
//! statistics files; a training run keeps them in `checkpoints/<step>/pretrained_model/`) into
//! our [`DiffusionPolicy`](sp_policy::DiffusionPolicy), which `save` writes as a checkpoint that `eval` and `serve` read.
//!
//! What is translated (research notes: docs/design/lerobot-diffusion-import.md): the network
//! (ResNet18 with GroupNorm or frozen BatchNorm, spatial softmax, the conditional UNet), the
//! camera order, the condition order, a shared camera encoder, per-camera pixel normalisation on
//! [0, 1] pixels (ImageNet's statistics by default), min-max / mean-std / quantile normalisation
//! of state and action with LeRobot's handling of constant dimensions, and the sampler (DDPM or
//! DDIM with the saved schedule; `num_inference_steps` or every training step). Refused by name:
//! other policy types and backbones, resizing inside the policy, environment-state inputs,
//! centre crops that torchvision rounds differently, legacy in-model statistics.

mod config;
mod stats;
mod weights;

use std::path::{Path, PathBuf};

use burn::prelude::*;

pub use config::{Feature, Features, LeRobotDiffusionConfig, Translation, translate};
pub use stats::Normalization;

use crate::rgb_encoder::rgb_policy;
use crate::{CONFIG_FILE, ImportError, Imported};

/// The format name in `imported.json`.
pub const FORMAT: &str = "lerobot-diffusion";

/// The folder holding `config.json`: `dir` itself, or its `pretrained_model/` (a LeRobot
/// training checkpoint folder).
fn model_dir(dir: &Path) -> Result<PathBuf, ImportError> {
    for candidate in [dir.to_path_buf(), dir.join("pretrained_model")] {
        if candidate.join(CONFIG_FILE).is_file() {
            return Ok(candidate);
        }
    }
    Err(ImportError::file(
        &dir.join(CONFIG_FILE),
        "is missing (give the folder LeRobot's save_pretrained wrote, e.g. outputs/train/<run>/checkpoints/last/pretrained_model, or the folder tools/export_diffusion_policy.py wrote)",
    ))
}

/// Reads the LeRobot policy in `dir` onto `device`.
pub fn import_lerobot(dir: &Path, device: &Device) -> Result<Imported, ImportError> {
    let dir = model_dir(dir)?;
    let file = LeRobotDiffusionConfig::read(&dir.join(CONFIG_FILE))?;
    let translation = translate(&file, &dir.join(CONFIG_FILE))?;
    let normalization = stats::read(&dir, &translation)?;
    let policy = rgb_policy(
        &translation.config,
        normalization.pixels,
        normalization.state,
        normalization.action,
        device,
    )?;
    let policy = weights::load(policy, &dir.join(weights::MODEL_FILE), &translation)?;
    Ok(Imported {
        policy,
        format: FORMAT,
        source: dir,
        cameras: translation.cameras,
        state_key: translation.state_key,
    })
}
