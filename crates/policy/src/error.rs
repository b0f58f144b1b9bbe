//! Errors of the policy layer, naming the field, key or shape at fault.

use sp_diffusion::DiffusionError;

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// A configuration that cannot be built or run.
    #[error("invalid config: `{field}` {reason}")]
    Config { field: String, reason: String },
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
    Write(#[from] sp_io::WriteError),
    #[error(transparent)]
    Diffusion(#[from] DiffusionError),
    #[error("invalid config: `encoder.transformer`")]
    Stereo(#[from] sp_stereo::StereoError),
    #[error("invalid config: `encoder.dino.vit`")]
    Vision(#[from] sp_vision::VisionError),
}

impl PolicyError {
    pub(crate) fn config(field: &str, reason: impl Into<String>) -> Self {
        Self::Config {
            field: field.to_string(),
            reason: reason.into(),
        }
    }
}
