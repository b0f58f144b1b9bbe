//! The dataset cameras a checkpoint's views were trained on, kept beside it (`train`) when its
//! recipe mapped them (`[stereo]`, e.g. RGB-DP on ALOHA's `top` alone), so that `eval --aloha`
//! renders the camera the policy saw and not the pair the dataset's views default to.

use std::path::Path;

use anyhow::Context;
use sp_data::StereoMapping;

/// In a checkpoint folder; absent when the views read the dataset's own pairs.
pub const CHECKPOINT_FILE: &str = "stereo_mapping.json";

/// Records `mapping` in `checkpoint` (nothing for an empty one).
pub fn write(checkpoint: &Path, mapping: &StereoMapping) -> anyhow::Result<()> {
    if mapping.is_empty() {
        return Ok(());
    }
    let path = checkpoint.join(CHECKPOINT_FILE);
    let json = serde_json::to_string_pretty(mapping)?;
    sp_io::write_bytes_atomically(&path, json.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// The mapping `checkpoint` was trained with; empty when it has no record.
pub fn read(checkpoint: &Path) -> anyhow::Result<StereoMapping> {
    let path = checkpoint.join(CHECKPOINT_FILE);
    if !path.exists() {
        return Ok(StereoMapping::default());
    }
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a stereo mapping", path.display()))
}
