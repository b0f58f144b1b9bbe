//! Errors of the diffusion head: every one names the field, key or shape at fault.

/// A configuration or input that the diffusion head refuses.
#[derive(Debug, thiserror::Error)]
pub enum DiffusionError {
    /// A configuration field holds a value that cannot work.
    #[error("invalid configuration: `{field}` {reason}")]
    InvalidConfig { field: &'static str, reason: String },
    /// A tensor has another shape than the configuration implies.
    #[error("shape mismatch for `{name}`: expected {expected:?}, found {found:?}")]
    Shape {
        name: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    /// A weight file that does not fit the model.
    #[error(transparent)]
    Weights(#[from] sp_weights::WeightError),
}

impl DiffusionError {
    pub(crate) fn config(field: &'static str, reason: impl Into<String>) -> Self {
        Self::InvalidConfig {
            field,
            reason: reason.into(),
        }
    }
}
