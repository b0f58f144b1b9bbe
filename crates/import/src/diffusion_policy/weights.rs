//! DP's state dict (`model.safetensors` of tools/export_diffusion_policy.py) into our policy's
//! parameters. DP's network is our `rgb` variant with the reference `ConditionalUnet1D`:
//! - `obs_encoder.obs_nets.<camera key>.` is one robomimic `VisualCore` per camera, our
//!   `encoder.cameras.<i>.`: `backbone.nets.{0,1,4..7}` are conv1, bn1 and layer1-4, `pool.nets` the
//!   keypoint convolution, `nets.3` the Linear. `VisualCore` registers its backbone and pool a
//!   second time inside `nets` (`nets.0.*`, `nets.1.*`): those copies must equal the originals
//!   and are then dropped;
//! - `model.` is the UNet, with the reference's key names (sp_diffusion's rules);
//! - the FiLM condition of every residual block is reordered from `shape_meta` order
//!   ([`film`]);
//! - the spatial softmax's temperature must be 1 (robomimic's default, fixed) and its grid match
//!   the crop; BatchNorm counters, the `_dummy_variable`s and the normalizer (read by
//!   [`super::normalizer`]) are not parameters.

use std::collections::HashMap;
use std::path::Path;

use sp_policy::DiffusionPolicy;
use sp_weights::{KeyMap, WeightSource, load_pytorch_weights};

use super::config::Translation;
use crate::ImportError;
use crate::film::{self, ConditionLayout};
use crate::rgb_encoder::check_keypoint_grid;
use crate::tensors::{self, NamedTensor};

pub const MODEL_FILE: &str = "model.safetensors";

const OBS_NETS: &str = "obs_encoder.obs_nets.";

/// Regex rewrites of the camera part after `encoder.cameras.<i>.`, applied before the UNet's.
const CAMERA_RULES: &[(&str, &str)] = &[
    (r"\.backbone\.nets\.0\.", ".backbone.conv1."),
    (r"\.backbone\.nets\.1\.", ".backbone.bn1."),
    (r"\.backbone\.nets\.4\.", ".backbone.layer1."),
    (r"\.backbone\.nets\.5\.", ".backbone.layer2."),
    (r"\.backbone\.nets\.6\.", ".backbone.layer3."),
    (r"\.backbone\.nets\.7\.", ".backbone.layer4."),
    (r"\.downsample\.0\.", ".downsample.conv."),
    (r"\.downsample\.1\.", ".downsample.norm."),
    (r"\.pool\.nets\.", ".pool.keypoints."),
    (r"^(encoder\.cameras\.\d+)\.nets\.3\.", "$1.linear."),
];

/// What DP saves that is not one of our parameters.
const IGNORED: &[&str] = &[
    r"\.num_batches_tracked$",
    r"\.pool\.(pos_x|pos_y|temperature)$",
    r"^(mask_generator\.)?_dummy_variable$",
    r"^normalizer\.params_dict\.",
];

/// `policy` (built from the translation's config) with every weight of DP's state dict
/// `tensors`, read from `path`.
pub fn load(
    policy: DiffusionPolicy,
    tensors: Vec<NamedTensor>,
    translation: &Translation,
    path: &Path,
) -> Result<DiffusionPolicy, ImportError> {
    let config = &translation.config;
    let ours: Vec<(&str, usize)> = translation
        .cameras
        .iter()
        .map(|k| {
            (
                k.as_str(),
                config.encoder.feature_dim() / translation.cameras.len(),
            )
        })
        .chain(translation.states.iter().map(|(k, d)| (k.as_str(), *d)))
        .collect();
    let source: Vec<(&str, usize)> = translation
        .condition
        .iter()
        .map(|(k, w)| (k.as_str(), *w))
        .collect();
    let layout = ConditionLayout::new(config, &ours, &source);
    let by_name: HashMap<&str, &NamedTensor> = tensors.iter().map(|t| (t.name.as_str(), t)).collect();
    let mut renamed = Vec::with_capacity(tensors.len());
    for tensor in &tensors {
        let name = tensor.name.as_str();
        if name.ends_with(".pool.pos_x") || name.ends_with(".pool.pos_y") {
            check_keypoint_grid(tensor, |n| vec![1, n], config, path)?;
        }
        if name.ends_with(".pool.temperature") && tensor.values != [1.0] {
            return Err(ImportError::key(
                path,
                name,
                format!(
                    "is {:?}; the spatial softmax is built with robomimic's fixed temperature 1",
                    tensor.values
                ),
            ));
        }
        let Some(rest) = name.strip_prefix(OBS_NETS) else {
            renamed.push(tensor.clone());
            continue;
        };
        let Some((camera, key)) = translation
            .cameras
            .iter()
            .enumerate()
            .find(|(_, key)| rest.starts_with(&format!("{key}.")))
        else {
            return Err(ImportError::key(
                path,
                name,
                format!(
                    "belongs to no camera of shape_meta ({})",
                    translation.cameras.join(", ")
                ),
            ));
        };
        let part = &rest[key.len() + 1..];
        if let Some(original) = registered_twice(part) {
            let original = format!("{OBS_NETS}{key}.{original}");
            check_copy(tensor, by_name.get(original.as_str()).copied(), &original, path)?;
            continue;
        }
        renamed.push(NamedTensor {
            name: format!("encoder.cameras.{camera}.{part}"),
            ..tensor.clone()
        });
    }
    let mut ours_tensors = Vec::with_capacity(renamed.len());
    for tensor in renamed {
        if tensor.name.starts_with("model.") && tensor.name.contains(".cond_encoder.1.") {
            ours_tensors.push(film::reorder(tensor, &layout, translation.film_scale, path)?);
        } else {
            ours_tensors.push(tensor);
        }
    }
    let bytes = tensors::serialize(&ours_tensors).map_err(|e| ImportError::file(path, e))?;
    // The UNet's rules under `model.` -> `unet.`.
    let unet_rules: Vec<(String, String)> = std::iter::once((r"^model\.".to_string(), "unet.".to_string()))
        .chain(
            sp_diffusion::unet::REFERENCE_KEY_RULES
                .iter()
                .map(|(pattern, replacement)| match pattern.strip_prefix('^') {
                    Some(anchored) => (format!(r"^unet\.{anchored}"), format!("unet.{replacement}")),
                    None => (pattern.to_string(), replacement.to_string()),
                }),
        )
        .collect();
    let rules: Vec<(&str, &str)> = CAMERA_RULES
        .iter()
        .copied()
        .chain(unet_rules.iter().map(|(p, r)| (p.as_str(), r.as_str())))
        .collect();
    let keys = KeyMap {
        rules: &rules,
        ignored: IGNORED,
        ..KeyMap::IDENTITY
    };
    load_pytorch_weights(policy, WeightSource::Bytes(bytes), keys).map_err(|e| ImportError::File {
        path: path.to_path_buf(),
        reason: e.reason,
    })
}

/// The original of a `VisualCore`'s second registration (`nets.0.x` is `backbone.x`, `nets.1.x`
/// is `pool.x`); None for every other key.
fn registered_twice(part: &str) -> Option<String> {
    if let Some(x) = part.strip_prefix("nets.0.") {
        return Some(format!("backbone.{x}"));
    }
    part.strip_prefix("nets.1.").map(|x| format!("pool.{x}"))
}

fn check_copy(
    copy: &NamedTensor,
    original: Option<&NamedTensor>,
    name: &str,
    path: &Path,
) -> Result<(), ImportError> {
    match original {
        Some(o) if o.shape == copy.shape && o.values == copy.values => Ok(()),
        Some(_) => Err(ImportError::key(
            path,
            &copy.name,
            format!(
                "differs from `{name}`: robomimic's VisualCore registers one module under both names, so the two must be equal"
            ),
        )),
        None => Err(ImportError::key(
            path,
            &copy.name,
            format!("is here without `{name}`, the module it is a second name of"),
        )),
    }
}
