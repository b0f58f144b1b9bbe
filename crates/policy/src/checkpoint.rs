//! Saving and loading a policy: `policy.json` (format version, config, normalizers) and
//! `weights.safetensors` (burn-store, our module paths), written as one folder atomically
//! (`sp_io`), so a reader never sees a half-written checkpoint.

use std::fs;
use std::path::Path;

use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};

use crate::{DiffusionPolicy, LinearNormalizer, PolicyConfig, PolicyError};

/// 2: the config carries the UNet architecture and the training recipe.
pub const FORMAT_VERSION: u32 = 2;
const META_FILE: &str = "policy.json";
const WEIGHTS_FILE: &str = "weights.safetensors";
const KIND: &str = "diffusion-policy";

#[derive(Debug, Serialize, Deserialize)]
struct PolicyMeta {
    format_version: u32,
    kind: String,
    config: PolicyConfig,
    state_normalizer: LinearNormalizer,
    action_normalizer: LinearNormalizer,
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> PolicyError {
    PolicyError::Checkpoint {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

impl DiffusionPolicy {
    /// Saves config, normalizers and weights into the folder `dir` (replaced atomically).
    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        let meta = PolicyMeta {
            format_version: FORMAT_VERSION,
            kind: KIND.into(),
            config: self.config().clone(),
            state_normalizer: self.state_normalizer.clone(),
            action_normalizer: self.action_normalizer.clone(),
        };
        sp_io::write_dir_atomically(dir, |tmp| {
            let meta_path = tmp.join(META_FILE);
            let json = serde_json::to_string_pretty(&meta).map_err(|e| io_error(&meta_path, e))?;
            sp_io::write_bytes_atomically(&meta_path, json.as_bytes())?;
            let weights_path = tmp.join(WEIGHTS_FILE);
            let mut store = SafetensorsStore::from_file(&weights_path);
            self.save_into(&mut store).map_err(|e| io_error(&weights_path, e))
        })
    }

    /// The config of a policy saved by [`Self::save`], without reading its weights.
    pub fn saved_config(dir: &Path) -> Result<PolicyConfig, PolicyError> {
        Ok(read_meta(dir)?.config)
    }

    /// Loads a policy saved by [`Self::save`] onto `device`; every weight must be present with
    /// the shape the saved config implies.
    pub fn load(dir: &Path, device: &Device) -> Result<Self, PolicyError> {
        let meta = read_meta(dir)?;
        Self::new(meta.config, meta.state_normalizer, meta.action_normalizer, device)?.load_weights(dir)
    }

    /// Replaces this policy's weights and normalizers with those saved in `dir` (keeping its
    /// parameter ids, which the EMA and the optimizer state are keyed by). The saved config must
    /// equal this policy's.
    pub fn load_weights(self, dir: &Path) -> Result<Self, PolicyError> {
        let meta_path = dir.join(META_FILE);
        let meta = read_meta(dir)?;
        if &meta.config != self.config() {
            return Err(io_error(
                &meta_path,
                "was saved with another policy configuration (encoder, dimensions, horizon, UNet or training schedule differ)",
            ));
        }
        let weights_path = dir.join(WEIGHTS_FILE);
        if !weights_path.exists() {
            return Err(io_error(&weights_path, "is missing"));
        }
        let mut policy = self.with_weights(SafetensorsStore::from_file(&weights_path), &weights_path)?;
        policy.state_normalizer = meta.state_normalizer;
        policy.action_normalizer = meta.action_normalizer;
        Ok(policy)
    }

    /// Every parameter from `store`, shapes checked; a missing or unused key is an error.
    fn with_weights(mut self, store: SafetensorsStore, origin: &Path) -> Result<Self, PolicyError> {
        let mut store = store.allow_partial(true).validate(true);
        let result = self.load_from(&mut store).map_err(|e| io_error(origin, e))?;
        if let Some(error) = result.errors.first() {
            return Err(io_error(origin, error));
        }
        if !result.missing.is_empty() || !result.unused.is_empty() {
            let missing: Vec<&str> = result.missing.iter().map(|(p, _)| p.as_str()).collect();
            return Err(io_error(
                origin,
                format!(
                    "missing keys [{}], unexpected keys [{}]",
                    missing.join(", "),
                    result.unused.join(", ")
                ),
            ));
        }
        Ok(self)
    }
}

fn read_meta(dir: &Path) -> Result<PolicyMeta, PolicyError> {
    let meta_path = dir.join(META_FILE);
    let text = fs::read_to_string(&meta_path).map_err(|e| io_error(&meta_path, e))?;
    let meta: PolicyMeta = serde_json::from_str(&text).map_err(|e| io_error(&meta_path, e))?;
    if meta.format_version != FORMAT_VERSION || meta.kind != KIND {
        return Err(io_error(
            &meta_path,
            format!(
                "is a `{}` checkpoint of format {}; this build reads `{KIND}` format {FORMAT_VERSION}",
                meta.kind, meta.format_version
            ),
        ));
    }
    Ok(meta)
}
