//! Policies trained elsewhere, turned into our checkpoint format so that `eval` and `serve` run
//! them without Python. [`import_policy`] reads either, telling them apart by `config.json`:
//!
//! - [`lerobot`]: a LeRobot `DiffusionPolicy` (`config.json`, `model.safetensors` and the
//!   normalisation statistics of its pre- and post-processor);
//! - [`diffusion_policy`]: a Diffusion Policy `DiffusionUnetHybridImagePolicy` checkpoint, exported
//!   by tools/export_diffusion_policy.py (`model.safetensors`, and the run's `config.json`).
//!
//! Both networks are the one our `rgb` variant builds; what differs (pixel normalisation, the
//! order of the condition, shared or duplicated camera encoders, normalisation of constant
//! dimensions) is translated exactly, and what we cannot run is refused by name.

pub mod diffusion_policy;
pub mod error;
mod film;
pub mod lerobot;
mod ordered;
pub mod provenance;
mod rgb_encoder;
mod scheduler;
mod tensors;

use std::path::{Path, PathBuf};

use burn::prelude::*;
use sp_policy::DiffusionPolicy;

pub use diffusion_policy::import_diffusion_policy;
pub use error::ImportError;
pub use lerobot::import_lerobot;
pub use provenance::Provenance;

/// The config file of both formats.
pub const CONFIG_FILE: &str = "config.json";

/// An imported policy and what a client of it needs to know.
#[derive(Debug)]
pub struct Imported {
    pub policy: DiffusionPolicy,
    /// [`lerobot::FORMAT`] or [`diffusion_policy::FORMAT`].
    pub format: &'static str,
    /// The folder the files were read from.
    pub source: PathBuf,
    /// The source's camera keys in the policy's view order (`observation.images.top`, ...).
    pub cameras: Vec<String>,
    /// The state the policy reads: the source's key (`observation.state`), or its keys
    /// concatenated in this order (`robot0_eef_pos + robot0_eef_quat + robot0_gripper_qpos`).
    pub state_key: String,
}

/// Reads the policy in `dir`: a Diffusion Policy export when its `config.json` has a
/// `policy._target_`, else a LeRobot policy (`dir` or its `pretrained_model/`).
pub fn import_policy(dir: &Path, device: &Device) -> Result<Imported, ImportError> {
    let config = dir.join(CONFIG_FILE);
    if config.is_file() {
        let text = std::fs::read_to_string(&config).map_err(|e| ImportError::file(&config, e.to_string()))?;
        let json: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| ImportError::file(&config, format!("is not JSON: {e}")))?;
        if json.pointer("/policy/_target_").is_some() {
            return import_diffusion_policy(dir, device);
        }
    }
    import_lerobot(dir, device)
}
