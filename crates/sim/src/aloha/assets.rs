//! Where gym-aloha's MuJoCo models are: installed by tools/setup_aloha.sh from the PyPI wheel
//! (never vendored), or wherever `STEREOPOLICY_ALOHA_ASSETS` points.

use std::path::PathBuf;

use crate::SimError;

/// The gym-aloha release whose models and task definitions these are.
pub const GYM_ALOHA_VERSION: &str = "0.1.5";

pub const ASSETS_ENV: &str = "STEREOPOLICY_ALOHA_ASSETS";

/// The folder of gym-aloha's assets, checked to hold the task models: `STEREOPOLICY_ALOHA_ASSETS`
/// when set, else `.aloha/` of the checkout this binary was built in, else `.aloha/` of the
/// current directory (a binary copied out of a checkout that has since moved or gone).
pub fn assets_dir() -> Result<PathBuf, SimError> {
    let installed = PathBuf::from(format!(".aloha/gym_aloha-{GYM_ALOHA_VERSION}/assets"));
    let candidates = match std::env::var_os(ASSETS_ENV) {
        Some(dir) => vec![PathBuf::from(dir)],
        None => vec![
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../..")
                .join(&installed),
            installed,
        ],
    };
    first_with_models(&candidates)
}

/// The first of `candidates` that holds gym-aloha's models; the error names every one tried.
fn first_with_models(candidates: &[PathBuf]) -> Result<PathBuf, SimError> {
    if let Some(dir) = candidates.iter().find(|dir| dir.join(PROBE).is_file()) {
        return Ok(dir.clone());
    }
    let tried: Vec<String> = candidates.iter().map(|dir| dir.display().to_string()).collect();
    Err(SimError::MissingAssets(format!(
        "gym-aloha {GYM_ALOHA_VERSION}'s models are not at {} (no {PROBE} there): run tools/setup_aloha.sh \
         (tools/setup.sh does), or point {ASSETS_ENV} at the `gym_aloha/assets` folder of that release",
        tried.join(" nor ")
    )))
}

/// A model every task reads: its presence marks a folder of gym-aloha's assets.
const PROBE: &str = "bimanual_viperx_insertion.xml";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_folder_that_holds_the_models_is_taken_and_a_miss_names_every_folder_tried() {
        let root = std::env::temp_dir().join(format!("sp-aloha-assets-{}", std::process::id()));
        let (empty, installed) = (root.join("moved-checkout"), root.join("cwd"));
        std::fs::create_dir_all(&empty).unwrap();
        std::fs::create_dir_all(&installed).unwrap();
        std::fs::write(installed.join(PROBE), "<mujoco/>").unwrap();

        let found = first_with_models(&[empty.clone(), installed.clone()]).unwrap();
        assert_eq!(found, installed);
        let message = first_with_models(std::slice::from_ref(&empty))
            .unwrap_err()
            .to_string();
        assert!(message.contains(&empty.display().to_string()), "{message}");
        assert!(
            message.contains(PROBE) && message.contains(ASSETS_ENV),
            "{message}"
        );
        std::fs::remove_dir_all(&root).unwrap();
    }
}
