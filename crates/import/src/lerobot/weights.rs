//! LeRobot's `model.safetensors` into our policy's parameters.
//!
//! LeRobot's network is our `rgb` variant layer for layer; the tensors change in three ways
//! before the key rules rename them and `sp_weights` loads them (transposing Linear weights,
//! checking every shape and key):
//! - a camera encoder shared by all cameras (LeRobot's default) is copied to each of ours;
//! - the FiLM condition of every residual block is reordered ([`film`]): LeRobot's condition
//!   holds, per observation step, `[state, camera 0, camera 1, ...]`, ours
//!   `[camera 0, camera 1, ..., state]`;
//! - FiLM without scale (`use_film_scale_modulation: false`) becomes our scale-and-bias FiLM with
//!   scale 1.

use std::path::Path;

use sp_policy::DiffusionPolicy;
use sp_weights::{KeyMap, WeightSource, load_pytorch_weights};

use super::config::Translation;
use crate::ImportError;
use crate::film::{self, ConditionLayout};
use crate::rgb_encoder::check_keypoint_grid;
use crate::tensors::{self, NamedTensor};

pub const MODEL_FILE: &str = "model.safetensors";

/// Regex rewrites from LeRobot's keys (with the camera index made explicit) to our module
/// paths, applied in order.
const KEY_RULES: &[(&str, &str)] = &[
    (r"^diffusion\.rgb_encoder\.(\d+)\.", "encoder.cameras.$1."),
    (r"\.backbone\.0\.", ".backbone.conv1."),
    (r"\.backbone\.1\.", ".backbone.bn1."),
    (r"\.backbone\.4\.", ".backbone.layer1."),
    (r"\.backbone\.5\.", ".backbone.layer2."),
    (r"\.backbone\.6\.", ".backbone.layer3."),
    (r"\.backbone\.7\.", ".backbone.layer4."),
    (r"\.downsample\.0\.", ".downsample.conv."),
    (r"\.downsample\.1\.", ".downsample.norm."),
    (r"\.pool\.nets\.", ".pool.keypoints."),
    (r"^(encoder\.cameras\.\d+)\.out\.", "$1.linear."),
    (r"^diffusion\.unet\.", "unet."),
    (
        r"^unet\.diffusion_step_encoder\.1\.",
        "unet.diffusion_step_encoder.linear_in.",
    ),
    (
        r"^unet\.diffusion_step_encoder\.3\.",
        "unet.diffusion_step_encoder.linear_out.",
    ),
    (
        r"^unet\.(down_modules|up_modules)\.(\d+)\.0\.",
        "unet.$1.$2.res1.",
    ),
    (
        r"^unet\.(down_modules|up_modules)\.(\d+)\.1\.",
        "unet.$1.$2.res2.",
    ),
    (
        r"^unet\.down_modules\.(\d+)\.2\.",
        "unet.down_modules.$1.downsample.",
    ),
    (r"^unet\.up_modules\.(\d+)\.2\.", "unet.up_modules.$1.upsample."),
    (r"\.conv1\.block\.0\.", ".block1.conv."),
    (r"\.conv1\.block\.1\.", ".block1.norm."),
    (r"\.conv2\.block\.0\.", ".block2.conv."),
    (r"\.conv2\.block\.1\.", ".block2.norm."),
    (r"\.cond_encoder\.1\.", ".cond_encoder."),
    (r"^unet\.final_conv\.0\.block\.0\.", "unet.final_block.conv."),
    (r"^unet\.final_conv\.0\.block\.1\.", "unet.final_block.norm."),
    (r"^unet\.final_conv\.1\.", "unet.final_conv."),
];

/// Buffers LeRobot saves that our modules compute: the spatial softmax's grid (checked for
/// its size below) and BatchNorm's step counter.
const IGNORED: &[&str] = &[r"\.pool\.pos_grid$", r"\.num_batches_tracked$"];

const SHARED_ENCODER: &str = "diffusion.rgb_encoder.";

/// `policy` (built from the translation's config) with every weight from LeRobot's
/// `model.safetensors` at `path`.
pub fn load(
    policy: DiffusionPolicy,
    path: &Path,
    translation: &Translation,
) -> Result<DiffusionPolicy, ImportError> {
    let tensors = tensors::read(path)?;
    if let Some(t) = tensors
        .iter()
        .find(|t| t.name.starts_with("normalize_inputs.") || t.name.starts_with("unnormalize_outputs."))
    {
        return Err(ImportError::key(
            path,
            &t.name,
            "is a normalisation buffer of a LeRobot checkpoint older than 0.4: convert it with LeRobot's processor/migrate_policy_normalization.py first",
        ));
    }
    let cameras = translation.cameras.len();
    let layout = ConditionLayout::state_first(&translation.config);
    let mut ours = Vec::with_capacity(tensors.len());
    for tensor in tensors {
        if tensor.name.ends_with(".pool.pos_grid") {
            // One (x, y) row per C5 position.
            check_keypoint_grid(&tensor, |n| vec![n, 2], &translation.config, path)?;
        }
        if tensor.name.contains(".cond_encoder.1.") {
            ours.push(film::reorder(tensor, &layout, translation.film_scale, path)?);
            continue;
        }
        match tensor.name.strip_prefix(SHARED_ENCODER) {
            Some(rest) if translation.shared_encoder => {
                for camera in 0..cameras {
                    ours.push(NamedTensor {
                        name: format!("{SHARED_ENCODER}{camera}.{rest}"),
                        ..tensor.clone()
                    });
                }
            }
            _ => ours.push(tensor),
        }
    }
    let bytes = tensors::serialize(&ours).map_err(|e| ImportError::file(path, e))?;
    let keys = KeyMap {
        rules: KEY_RULES,
        ignored: IGNORED,
        ..KeyMap::IDENTITY
    };
    load_pytorch_weights(policy, WeightSource::Bytes(bytes), keys).map_err(|e| ImportError::File {
        path: path.to_path_buf(),
        reason: e.reason,
    })
}
