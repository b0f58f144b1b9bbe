//! Linear normalizer, as Diffusion Policy's `LinearNormalizer` in `limits` mode: per dimension,
//! min-max to [-1, 1]; dimensions with a range under 1e-4 map to 0; chosen dimensions (such as
//! quaternions) pass through unchanged. Fitted once from data and saved with the policy.
//! Imported policies keep their own statistics in the same form ([`LinearNormalizer::min_max`]).

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::PolicyError;

const RANGE_EPS: f32 = 1e-4;

/// y = (x - shift) * scale + offset, per dimension of the last axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinearNormalizer {
    pub scale: Vec<f32>,
    pub offset: Vec<f32>,
    /// Subtracted before scaling; empty for zeros (what `fit` writes). Keeping the minimum here
    /// keeps LeRobot's `2 (x - min) / (max - min) - 1` exact in f32 where the range is tiny.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub shift: Vec<f32>,
}

impl LinearNormalizer {
    /// Fits min-max statistics of `rows` (N rows of D values, row-major) for field `field`.
    /// `identity_dims` keep scale 1 and offset 0.
    pub fn fit(field: &str, rows: &[f32], dim: usize, identity_dims: &[usize]) -> Result<Self, PolicyError> {
        if dim == 0 || rows.is_empty() || !rows.len().is_multiple_of(dim) {
            return Err(PolicyError::Data {
                field: field.to_string(),
                reason: format!("{} values do not form rows of {dim}", rows.len()),
            });
        }
        if let Some(&d) = identity_dims.iter().find(|&&d| d >= dim) {
            return Err(PolicyError::Data {
                field: field.to_string(),
                reason: format!("identity dimension {d} is out of range for dimension {dim}"),
            });
        }
        let mut min = vec![f32::INFINITY; dim];
        let mut max = vec![f32::NEG_INFINITY; dim];
        for (i, row) in rows.chunks_exact(dim).enumerate() {
            for (d, &v) in row.iter().enumerate() {
                if !v.is_finite() {
                    return Err(PolicyError::Data {
                        field: field.to_string(),
                        reason: format!("non-finite value {v} at row {i}, dimension {d}"),
                    });
                }
                min[d] = min[d].min(v);
                max[d] = max[d].max(v);
            }
        }
        let (mut scale, mut offset) = (vec![1.0; dim], vec![0.0; dim]);
        for d in 0..dim {
            if identity_dims.contains(&d) {
                continue;
            }
            let range = max[d] - min[d];
            if range < RANGE_EPS {
                offset[d] = -min[d];
            } else {
                scale[d] = 2.0 / range;
                offset[d] = -1.0 - scale[d] * min[d];
            }
        }
        Ok(Self {
            scale,
            offset,
            shift: Vec::new(),
        })
    }

    /// LeRobot's MIN_MAX: `2 (x - min) / d - 1` with `d = max - min`, and `d = eps` where the
    /// range is exactly 0. Refused (naming `field`) when the lengths differ or a value is not
    /// finite.
    pub fn min_max(field: &str, min: &[f32], max: &[f32], eps: f32) -> Result<Self, PolicyError> {
        check_stats(field, min, max)?;
        let scale = min
            .iter()
            .zip(max)
            .map(|(lo, hi)| {
                let range = hi - lo;
                2.0 / if range == 0.0 { eps } else { range }
            })
            .collect();
        Ok(Self {
            scale,
            offset: vec![-1.0; min.len()],
            shift: min.to_vec(),
        })
    }

    /// LeRobot's MEAN_STD: `(x - mean) / (std + eps)`.
    pub fn mean_std(field: &str, mean: &[f32], std: &[f32], eps: f32) -> Result<Self, PolicyError> {
        check_stats(field, mean, std)?;
        Ok(Self {
            scale: std.iter().map(|s| 1.0 / (s + eps)).collect(),
            offset: vec![0.0; mean.len()],
            shift: mean.to_vec(),
        })
    }

    /// The identity map on `dim` dimensions.
    pub fn identity(dim: usize) -> Self {
        Self {
            scale: vec![1.0; dim],
            offset: vec![0.0; dim],
            shift: Vec::new(),
        }
    }

    pub fn dim(&self) -> usize {
        self.scale.len()
    }

    fn broadcast<const D: usize>(&self, values: &[f32], device: &Device) -> Tensor<D> {
        let mut shape = [1usize; D];
        shape[D - 1] = values.len();
        Tensor::<1>::from_floats(values, device).reshape(shape)
    }

    /// (..., D) -> (..., D) in normalised units.
    pub fn normalize<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let device = x.device();
        let x = if self.shift.is_empty() {
            x
        } else {
            x - self.broadcast::<D>(&self.shift, &device)
        };
        x * self.broadcast::<D>(&self.scale, &device) + self.broadcast::<D>(&self.offset, &device)
    }

    /// (..., D) normalised -> (..., D) in data units.
    pub fn unnormalize<const D: usize>(&self, y: Tensor<D>) -> Tensor<D> {
        let device = y.device();
        let x = (y - self.broadcast::<D>(&self.offset, &device)) / self.broadcast::<D>(&self.scale, &device);
        if self.shift.is_empty() {
            x
        } else {
            x + self.broadcast::<D>(&self.shift, &device)
        }
    }
}

/// Two statistics vectors of one length, every value finite.
fn check_stats(field: &str, a: &[f32], b: &[f32]) -> Result<(), PolicyError> {
    let bad = |reason: String| PolicyError::Data {
        field: field.to_string(),
        reason,
    };
    if a.is_empty() || a.len() != b.len() {
        return Err(bad(format!("statistics of {} and {} values", a.len(), b.len())));
    }
    if let Some((d, v)) = a.iter().chain(b).enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(bad(format!(
            "non-finite statistic {v} (dimension {})",
            d % a.len()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_range_to_unit_interval_and_back() {
        let rows = [0.0, 5.0, 3.0, 2.0, 5.0, 0.5, 4.0, 5.0, -0.5];
        let n = LinearNormalizer::fit("action", &rows, 3, &[2]).unwrap();
        let device = Device::flex();
        let x = Tensor::<2>::from_data(TensorData::new(rows.to_vec(), [3, 3]), &device);
        let y = n.normalize(x.clone()).into_data().try_to_vec::<f32>().unwrap();
        // dim 0: [0, 4] -> [-1, 1]; dim 1 constant -> 0; dim 2 identity.
        let expected = [-1.0, 0.0, 3.0, 0.0, 0.0, 0.5, 1.0, 0.0, -0.5];
        for (a, b) in y.iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{y:?}");
        }
        let back = n
            .unnormalize(n.normalize(x))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for (a, b) in back.iter().zip(rows) {
            assert!((a - b).abs() < 1e-5);
        }
    }

    #[test]
    fn lerobot_min_max_keeps_a_constant_dimension_exact() {
        // dim 0: [2, 6]; dim 1 constant at 1000.5 (LeRobot divides by eps there).
        let n = LinearNormalizer::min_max("action", &[2.0, 1000.5], &[6.0, 1000.5], 1e-8).unwrap();
        let device = Device::flex();
        let x = Tensor::<2>::from_data(TensorData::new(vec![4.0, 1000.5], [1, 2]), &device);
        let y = n.normalize(x).into_data().try_to_vec::<f32>().unwrap();
        assert_eq!(y, vec![0.0, -1.0]);
        let y = Tensor::<2>::from_data(TensorData::new(vec![1.0, 0.3], [1, 2]), &device);
        let back = n.unnormalize(y).into_data().try_to_vec::<f32>().unwrap();
        // LeRobot: (y + 1) / 2 * d + min.
        assert_eq!(back, vec![6.0, 1000.5]);
        let err = LinearNormalizer::min_max("observation.state", &[0.0], &[f32::NAN], 1e-8)
            .unwrap_err()
            .to_string();
        assert!(err.contains("observation.state") && err.contains("NaN"), "{err}");
    }

    #[test]
    fn refuses_nan_naming_field_and_dimension() {
        let err = LinearNormalizer::fit("action", &[0.0, f32::NAN], 2, &[])
            .unwrap_err()
            .to_string();
        assert!(err.contains("action") && err.contains("dimension 1"), "{err}");
    }
}
