//! A Diffusion Policy checkpoint (real-stanford/diffusion_policy's
//! `DiffusionUnetHybridImagePolicy`, the policy of its image configs) into our
//! [`DiffusionPolicy`](sp_policy::DiffusionPolicy). DP saves a dill pickle; tools/export_diffusion_policy.py turns it into the
//! two files read here: `model.safetensors` (the EMA weights) and `config.json` (the resolved run
//! config).
//!
//! What is translated (research notes: docs/design/diffusion-policy-import.md): robomimic's
//! encoder per camera (ResNet18 with GroupNorm or BatchNorm on its running statistics, spatial
//! softmax, Linear, ReLU) and the reference UNet, the condition in `shape_meta` order, the
//! low-dim keys concatenated into our state, DP's per-key `x * scale + offset` normaliser
//! (cameras' as pixel affines), the centre crop of `eval_fixed_crop`, and the sampler (DDPM or
//! DDIM with `num_inference_steps`). Refused by name: other policy classes, inpainting
//! conditions, random crops at evaluation, crops that torchvision centres otherwise,
//! schedulers we do not run the same way.

mod config;
mod normalizer;
mod weights;

use std::path::Path;

use burn::prelude::*;

pub use config::{DiffusionPolicyRun, POLICY_CLASS, Translation, translate};
pub use weights::MODEL_FILE;

use crate::rgb_encoder::rgb_policy;
use crate::{CONFIG_FILE, ImportError, Imported};

/// The format name in `imported.json`.
pub const FORMAT: &str = "diffusion-policy";

/// Reads the exported DP policy in `dir` onto `device`.
pub fn import_diffusion_policy(dir: &Path, device: &Device) -> Result<Imported, ImportError> {
    let config_path = dir.join(CONFIG_FILE);
    let run = DiffusionPolicyRun::read(&config_path)?;
    let translation = translate(&run, &config_path)?;
    let model_path = dir.join(MODEL_FILE);
    let tensors = crate::tensors::read(&model_path)?;
    let normalization = normalizer::read(&tensors, &translation, &model_path)?;
    let policy = rgb_policy(
        &translation.config,
        normalization.pixels,
        normalization.state,
        normalization.action,
        device,
    )?;
    let policy = weights::load(policy, tensors, &translation, &model_path)?;
    let states: Vec<&str> = translation.states.iter().map(|(k, _)| k.as_str()).collect();
    Ok(Imported {
        policy,
        format: FORMAT,
        source: dir.to_path_buf(),
        cameras: translation.cameras,
        state_key: states.join(" + "),
    })
}
