//! Linear normalizer, as Diffusion Policy's `LinearNormalizer` in `limits` mode: per dimension,
//! min-max to [-1, 1]; dimensions with a range under 1e-4 map to 0; chosen dimensions (such as
//! quaternions) pass through unchanged. Fitted once from data and saved with the policy.

use burn::prelude::*;
use serde::{Deserialize, Serialize};

use crate::PolicyError;

const RANGE_EPS: f32 = 1e-4;

/// y = x * scale + offset, per dimension of the last axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinearNormalizer {
    pub scale: Vec<f32>,
    pub offset: Vec<f32>,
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
        Ok(Self { scale, offset })
    }

    /// The identity map on `dim` dimensions.
    pub fn identity(dim: usize) -> Self {
        Self {
            scale: vec![1.0; dim],
            offset: vec![0.0; dim],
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
        x * self.broadcast::<D>(&self.scale, &device) + self.broadcast::<D>(&self.offset, &device)
    }

    /// (..., D) normalised -> (..., D) in data units.
    pub fn unnormalize<const D: usize>(&self, y: Tensor<D>) -> Tensor<D> {
        let device = y.device();
        (y - self.broadcast::<D>(&self.offset, &device)) / self.broadcast::<D>(&self.scale, &device)
    }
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
    fn refuses_nan_naming_field_and_dimension() {
        let err = LinearNormalizer::fit("action", &[0.0, f32::NAN], 2, &[])
            .unwrap_err()
            .to_string();
        assert!(err.contains("action") && err.contains("dimension 1"), "{err}");
    }
}
