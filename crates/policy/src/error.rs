//! Errors of the policy layer, naming the field, key or shape at fault.

use sp_diffusion::DiffusionError;

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// Data that cannot be used to fit or run the policy.
    #[error("bad data for `{field}`: {reason}")]
    Data { field: String, reason: String },
    /// An input tensor of the wrong shape.
    #[error("shape mismatch for `{name}`: expected {expected:?}, found {found:?}")]
    Shape {
        name: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    /// A checkpoint that cannot be written or read.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        path: std::path::PathBuf,
        reason: String,
    },
    #[error(transparent)]
    Diffusion(#[from] DiffusionError),
}
