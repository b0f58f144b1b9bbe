//! What both importers check of robomimic's RGB encoder (LeRobot's `DiffusionRgbEncoder` and
//! Diffusion Policy's `VisualCore` are the same network): the centre crop and the spatial
//! softmax's grid.

use std::path::Path;

use burn::prelude::*;
use sp_policy::encoder::{EncoderConfig, PixelNorm};
use sp_policy::{DiffusionPolicy, LinearNormalizer, PolicyConfig};

use crate::ImportError;
use crate::tensors::NamedTensor;

/// The policy of `config` (an `rgb` encoder) with these normalisers and one pixel affine per
/// camera, its weights still to load.
pub fn rgb_policy(
    config: &PolicyConfig,
    pixels: Vec<PixelNorm>,
    state: LinearNormalizer,
    action: LinearNormalizer,
    device: &Device,
) -> Result<DiffusionPolicy, ImportError> {
    let mut config = config.clone();
    if let EncoderConfig::Rgb(rgb) = &mut config.encoder {
        rgb.pixel_norm = pixels;
    }
    Ok(DiffusionPolicy::new(config, state, action, device)?)
}

/// Refuses a centre crop of `crop` from `image` that torchvision places elsewhere than ours:
/// torchvision centres at round((H - h) / 2), half to even, ours at floor; they differ when the
/// margin is 3 mod 4. `key` names the crop in the source's config.
pub fn check_centre_crop(
    image: [usize; 2],
    crop: [usize; 2],
    path: &Path,
    key: &str,
) -> Result<(), ImportError> {
    for axis in 0..2 {
        let (size, side) = (image[axis], crop[axis]);
        if side > size {
            return Err(ImportError::key(
                path,
                key,
                format!("{crop:?} is larger than the images {image:?}"),
            ));
        }
        if (size - side) % 4 == 3 {
            return Err(ImportError::key(
                path,
                key,
                format!(
                    "{crop:?} of {image:?} leaves a margin of {} pixels, where torchvision's centre crop (round half to even) and ours (floor) differ by one pixel",
                    size - side
                ),
            ));
        }
    }
    Ok(())
}

/// The C5 feature map of the policy's crops: ResNet18's stem and stages halve the size five
/// times, rounding up.
fn c5_grid(config: &PolicyConfig) -> [usize; 2] {
    let crop = config.encoder.images().map_or([0, 0], |i| i.crop_size);
    crop.map(|s| (0..5).fold(s, |s, _| s.div_ceil(2)))
}

/// A saved spatial-softmax grid (one value or row per C5 position) must have `shape(positions)`:
/// ours is computed from the crop, so the two must agree on the feature map's size.
pub fn check_keypoint_grid(
    tensor: &NamedTensor,
    shape: impl Fn(usize) -> Vec<usize>,
    config: &PolicyConfig,
    path: &Path,
) -> Result<(), ImportError> {
    let [h, w] = c5_grid(config);
    let expected = shape(h * w);
    if tensor.shape != expected {
        let crop = config.encoder.images().map_or([0, 0], |i| i.crop_size);
        return Err(ImportError::key(
            path,
            &tensor.name,
            format!(
                "has shape {:?}; crops of {crop:?} give a {h}x{w} feature map ({} positions, shape {expected:?})",
                tensor.shape,
                h * w
            ),
        ));
    }
    Ok(())
}
