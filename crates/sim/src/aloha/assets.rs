//! Where gym-aloha's MuJoCo models are: installed by tools/setup_aloha.sh from the PyPI wheel
//! (never vendored), or wherever `STEREOPOLICY_ALOHA_ASSETS` points.

use std::path::PathBuf;

use crate::SimError;

/// The gym-aloha release whose models and task definitions these are.
pub const GYM_ALOHA_VERSION: &str = "0.1.5";

pub const ASSETS_ENV: &str = "STEREOPOLICY_ALOHA_ASSETS";

/// The folder of gym-aloha's assets, checked to hold the task models.
pub fn assets_dir() -> Result<PathBuf, SimError> {
    let dir = match std::env::var_os(ASSETS_ENV) {
        Some(dir) => PathBuf::from(dir),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(format!(".aloha/gym_aloha-{GYM_ALOHA_VERSION}/assets")),
    };
    let probe = dir.join("bimanual_viperx_insertion.xml");
    if !probe.is_file() {
        return Err(SimError::MissingAssets(format!(
            "gym-aloha {GYM_ALOHA_VERSION}'s models are not at {} (no {}): run tools/setup_aloha.sh \
             (tools/setup.sh does), or point {ASSETS_ENV} at the `gym_aloha/assets` folder of that release",
            dir.display(),
            probe.display()
        )));
    }
    Ok(dir)
}
