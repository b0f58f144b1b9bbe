//! Named f32 tensors read from and written to safetensors bytes.

use std::path::Path;

use safetensors::{Dtype, SafeTensors};

use crate::ImportError;

/// One tensor: name, shape, row-major values.
#[derive(Debug, Clone, PartialEq)]
pub struct NamedTensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub values: Vec<f32>,
}

impl NamedTensor {
    pub fn new(name: impl Into<String>, shape: Vec<usize>, values: Vec<f32>) -> Self {
        Self {
            name: name.into(),
            shape,
            values,
        }
    }
}

/// Every tensor of the safetensors file `path`, by name, as f32: f64 is narrowed, and integer
/// tensors (BatchNorm's `num_batches_tracked` counters, which PyTorch saves as i64) are read as
/// floats; other dtypes are refused by key.
pub fn read(path: &Path) -> Result<Vec<NamedTensor>, ImportError> {
    let bytes = std::fs::read(path).map_err(|e| ImportError::file(path, e.to_string()))?;
    let file = SafeTensors::deserialize(&bytes)
        .map_err(|e| ImportError::file(path, format!("is not a safetensors file: {e}")))?;
    let mut tensors = Vec::new();
    for (name, view) in file.tensors() {
        let data = view.data();
        let values: Vec<f32> = match view.dtype() {
            Dtype::F32 => data
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect(),
            Dtype::F64 => data
                .chunks_exact(8)
                .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32)
                .collect(),
            Dtype::I64 => data
                .chunks_exact(8)
                .map(|b| i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32)
                .collect(),
            Dtype::I32 => data
                .chunks_exact(4)
                .map(|b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32)
                .collect(),
            other => {
                return Err(ImportError::key(
                    path,
                    &name,
                    format!("is {other:?}; only F32, F64, I64 and I32 tensors are read"),
                ));
            }
        };
        tensors.push(NamedTensor::new(name, view.shape().to_vec(), values));
    }
    tensors.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(tensors)
}

/// The tensors as safetensors bytes (f32, little-endian).
pub fn serialize(tensors: &[NamedTensor]) -> Result<Vec<u8>, String> {
    let bytes: Vec<Vec<u8>> = tensors
        .iter()
        .map(|t| t.values.iter().flat_map(|v| v.to_le_bytes()).collect())
        .collect();
    let views = tensors
        .iter()
        .zip(&bytes)
        .map(|(t, data)| {
            safetensors::tensor::TensorView::new(Dtype::F32, t.shape.clone(), data)
                .map(|view| (t.name.clone(), view))
                .map_err(|e| format!("{}: {e}", t.name))
        })
        .collect::<Result<Vec<_>, _>>()?;
    safetensors::serialize(views, None).map_err(|e| e.to_string())
}
