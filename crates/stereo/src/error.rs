//! Errors of the Stereo Transformer: a configuration it cannot be built from, naming the field.

#[derive(Debug, thiserror::Error)]
pub enum StereoError {
    #[error("invalid config: `{field}` {reason}")]
    Config { field: &'static str, reason: String },
}

impl StereoError {
    pub(crate) fn config(field: &'static str, reason: impl Into<String>) -> Self {
        Self::Config {
            field,
            reason: reason.into(),
        }
    }
}
