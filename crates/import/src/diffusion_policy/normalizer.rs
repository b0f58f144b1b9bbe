//! DP's `LinearNormalizer` from the state dict (`normalizer.params_dict.<key>.{scale,offset}`,
//! `y = x * scale + offset` per key, inverted as `(y - offset) / scale`) into our normalizers: the
//! low-dim keys' values concatenated into our state normaliser, the action's copied, and each
//! camera's (DP maps [0, 1] pixels to [-1, 1] with scale 2 and offset -1) as a pixel affine on
//! our [-1, 1] pixels.

use std::path::Path;

use sp_policy::LinearNormalizer;
use sp_policy::encoder::PixelNorm;

use super::config::Translation;
use crate::ImportError;
use crate::tensors::NamedTensor;

pub const PREFIX: &str = "normalizer.params_dict.";

/// Our form of the policy's normalisation.
#[derive(Debug, Clone)]
pub struct Normalization {
    pub state: LinearNormalizer,
    pub action: LinearNormalizer,
    /// One per camera, in the translation's camera order.
    pub pixels: Vec<PixelNorm>,
}

/// Reads the normalizer of the state dict `tensors` (of the file `path`).
pub fn read(
    tensors: &[NamedTensor],
    translation: &Translation,
    path: &Path,
) -> Result<Normalization, ImportError> {
    let field = |key: &str, name: &str| -> Result<&[f32], ImportError> {
        let full = format!("{PREFIX}{key}.{name}");
        tensors
            .iter()
            .find(|t| t.name == full)
            .map(|t| t.values.as_slice())
            .ok_or_else(|| {
                ImportError::key(
                    path,
                    &full,
                    format!("is missing: DP's normalizer holds a scale and an offset for every observation key and the action (`{key}` is in shape_meta)"),
                )
            })
    };
    // scale and offset of `key`, `len` values each.
    let affine = |key: &str, lens: &[usize]| -> Result<(Vec<f32>, Vec<f32>), ImportError> {
        let (scale, offset) = (field(key, "scale")?, field(key, "offset")?);
        for (name, values) in [("scale", scale), ("offset", offset)] {
            if !lens.contains(&values.len()) {
                return Err(ImportError::key(
                    path,
                    &format!("{PREFIX}{key}.{name}"),
                    format!(
                        "has {} values; {} are needed",
                        values.len(),
                        lens.iter()
                            .map(|l| l.to_string())
                            .collect::<Vec<_>>()
                            .join(" or ")
                    ),
                ));
            }
        }
        if let Some(i) = scale.iter().position(|s| !s.is_finite() || *s == 0.0) {
            return Err(ImportError::key(
                path,
                &format!("{PREFIX}{key}.scale"),
                format!("is {} at {i}; an invertible scale is needed", scale[i]),
            ));
        }
        Ok((scale.to_vec(), offset.to_vec()))
    };
    let mut state = LinearNormalizer::identity(0);
    for (key, dim) in &translation.states {
        let (scale, offset) = affine(key, &[*dim])?;
        state.scale.extend(scale);
        state.offset.extend(offset);
    }
    let (scale, offset) = affine("action", &[translation.config.action_dim])?;
    let action = LinearNormalizer {
        scale,
        offset,
        shift: Vec::new(),
    };
    let pixels = translation
        .cameras
        .iter()
        .map(|key| {
            let (scale, offset) = affine(key, &[1, 3])?;
            let channel = |v: &[f32], c: usize| if v.len() == 1 { v[0] } else { v[c] };
            Ok(PixelNorm::affine_of_unit_pixels(
                std::array::from_fn(|c| channel(&scale, c)),
                std::array::from_fn(|c| channel(&offset, c)),
            ))
        })
        .collect::<Result<_, ImportError>>()?;
    Ok(Normalization {
        state,
        action,
        pixels,
    })
}
