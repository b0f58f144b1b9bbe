//! Import errors: each names the file and, where there is one, the key at fault.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// A file that cannot be read or parsed.
    #[error("{}: {reason}", path.display())]
    File { path: PathBuf, reason: String },
    /// A key of a file holds something we cannot translate.
    #[error("{}: `{key}` {reason}", path.display())]
    Key {
        path: PathBuf,
        key: String,
        reason: String,
    },
    #[error(transparent)]
    Policy(#[from] sp_policy::PolicyError),
    #[error(transparent)]
    Weights(#[from] sp_weights::WeightError),
}

impl ImportError {
    pub(crate) fn file(path: &std::path::Path, reason: impl Into<String>) -> Self {
        Self::File {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }

    pub(crate) fn key(path: &std::path::Path, key: &str, reason: impl Into<String>) -> Self {
        Self::Key {
            path: path.to_path_buf(),
            key: key.to_string(),
            reason: reason.into(),
        }
    }
}
