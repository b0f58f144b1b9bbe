//! LeRobot's `model.safetensors` into our policy's parameters.
//!
//! LeRobot's network is our `rgb` variant layer for layer; the tensors change in three ways
//! before the key rules rename them and `sp_weights` loads them (transposing Linear weights,
//! checking every shape and key):
//! - a camera encoder shared by all cameras (LeRobot's default) is copied to each of ours;
//! - the FiLM condition of every residual block is reordered: LeRobot's condition holds, per
//!   observation step, `[state, camera 0, camera 1, ...]`, ours `[camera 0, camera 1, ..., state]`
//!   (the columns of each `cond_encoder` weight are permuted; the Mish before it acts per value);
//! - FiLM without scale (`use_film_scale_modulation: false`) becomes our scale-and-bias FiLM with
//!   scale 1: zero weight rows and unit biases above LeRobot's bias rows.

use std::path::Path;

use sp_policy::DiffusionPolicy;
use sp_weights::{KeyMap, WeightSource, load_pytorch_weights};

use super::config::Translation;
use crate::ImportError;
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
    let mut ours = Vec::with_capacity(tensors.len());
    for tensor in tensors {
        if tensor.name.ends_with(".pool.pos_grid") {
            check_keypoint_grid(&tensor, path, translation)?;
        }
        if tensor.name.contains(".cond_encoder.1.") {
            ours.push(film_condition(tensor, translation, path)?);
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

/// LeRobot's spatial-softmax grid has one row per C5 pixel; ours is computed from the crop,
/// so the two must agree on the feature map's size.
fn check_keypoint_grid(
    tensor: &NamedTensor,
    path: &Path,
    translation: &Translation,
) -> Result<(), ImportError> {
    let crop = translation
        .config
        .encoder
        .images()
        .map_or([0, 0], |i| i.crop_size);
    // ResNet18's stem and stages halve the size five times, rounding up.
    let c5 = |s: usize| (0..5).fold(s, |s, _| s.div_ceil(2));
    let pixels = c5(crop[0]) * c5(crop[1]);
    if tensor.shape != [pixels, 2] {
        return Err(ImportError::key(
            path,
            &tensor.name,
            format!(
                "has shape {:?}; crops of {crop:?} give a {}x{} feature map ({pixels} positions)",
                tensor.shape,
                c5(crop[0]),
                c5(crop[1])
            ),
        ));
    }
    Ok(())
}

/// A FiLM `cond_encoder.1` weight (rows, E + To*W) or bias (rows) in our condition order, with
/// scale rows added when LeRobot's FiLM has none.
fn film_condition(
    tensor: NamedTensor,
    translation: &Translation,
    path: &Path,
) -> Result<NamedTensor, ImportError> {
    let config = &translation.config;
    let step_dim = config.unet.step_embed_dim;
    let state = config.state_dim;
    let features = config.encoder.feature_dim();
    let width = features + state;
    let cond = step_dim + config.obs_steps * width;
    let is_weight = tensor.name.ends_with(".weight");
    let NamedTensor { name, shape, values } = tensor;
    if !is_weight && shape.len() != 1 {
        return Err(ImportError::key(
            path,
            &name,
            format!("has shape {shape:?}; a FiLM bias is one vector"),
        ));
    }
    if is_weight && (shape.len() != 2 || shape[1] != cond) {
        return Err(ImportError::key(
            path,
            &name,
            format!(
                "has shape {shape:?}; the condition is {cond} wide (step embedding {step_dim} + {} steps x ({features} camera features + {state} state))",
                config.obs_steps
            ),
        ));
    }
    let (shape, values) = if is_weight {
        // ours[:, E + s*W + k] = lerobot[:, E + s*W + (k < F ? Ds + k : k - F)]
        let source_column = |j: usize| {
            if j < step_dim {
                return j;
            }
            let (s, k) = ((j - step_dim) / width, (j - step_dim) % width);
            step_dim + s * width + if k < features { state + k } else { k - features }
        };
        let permuted: Vec<f32> = values
            .chunks_exact(cond)
            .flat_map(|row| (0..cond).map(move |j| row[source_column(j)]))
            .collect();
        (shape, permuted)
    } else {
        (shape, values)
    };
    if translation.film_scale {
        return Ok(NamedTensor { name, shape, values });
    }
    // Bias-only FiLM as scale 1: rows [zeros; LeRobot's] and biases [ones; LeRobot's].
    let rows = shape[0];
    let (shape, values) = if is_weight {
        (vec![2 * rows, cond], [vec![0.0; rows * cond], values].concat())
    } else {
        (vec![2 * rows], [vec![1.0; rows], values].concat())
    };
    Ok(NamedTensor { name, shape, values })
}
