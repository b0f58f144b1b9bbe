//! Errors of the vision backbones: a configuration one cannot be built from, naming the field.

#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    #[error("invalid config: `{field}` {reason}")]
    Config { field: &'static str, reason: String },
}

impl VisionError {
    pub(crate) fn config(field: &'static str, reason: impl Into<String>) -> Self {
        Self::Config {
            field,
            reason: reason.into(),
        }
    }
}
