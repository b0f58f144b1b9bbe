//! `imported.json` beside an imported checkpoint's `policy.json`: where the policy came from and
//! how a client talks to it. `serve` and `eval` read it, so an imported policy runs with its own
//! sampler and its cameras in their order unless told otherwise.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::ImportError;

pub const PROVENANCE_FILE: &str = "imported.json";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// The folder the policy was read from.
    pub source: String,
    /// `lerobot-diffusion`.
    pub format: String,
    /// The policy's views in order, named by the source's keys (`observation.images.top`).
    pub cameras: Vec<String>,
    pub state_key: String,
    /// The sampler the policy was configured with (`ddpm-100`, `ddim-10`).
    pub sampler: String,
}

impl Provenance {
    fn path(checkpoint: &Path) -> PathBuf {
        checkpoint.join(PROVENANCE_FILE)
    }

    /// Writes `imported.json` into the checkpoint folder (atomically).
    pub fn write(&self, checkpoint: &Path) -> Result<(), ImportError> {
        let path = Self::path(checkpoint);
        let json = serde_json::to_string_pretty(self).map_err(|e| ImportError::file(&path, e.to_string()))?;
        sp_io::write_bytes_atomically(&path, json.as_bytes())
            .map_err(|e| ImportError::file(&path, e.to_string()))
    }

    /// The provenance of an imported checkpoint; None for a checkpoint trained here.
    pub fn read(checkpoint: &Path) -> Result<Option<Self>, ImportError> {
        let path = Self::path(checkpoint);
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| ImportError::file(&path, e.to_string()))?;
        serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| ImportError::file(&path, e.to_string()))
    }
}
