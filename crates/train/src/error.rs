//! Errors of the training loop, naming the step, file or hook at fault.

use std::path::PathBuf;

use sp_policy::PolicyError;

/// Anything that stops a run; the policy layer's errors pass through with their context.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error("the training data has no windows")]
    EmptyData,
    #[error("the loss became {value} at step {step}")]
    NonFiniteLoss { step: usize, value: f32 },
    /// The resumable state folder cannot be read, written, or does not fit this run.
    #[error("training state {path}: {reason}")]
    State { path: PathBuf, reason: String },
    #[error(transparent)]
    Write(#[from] sp_io::WriteError),
    #[error("optimizer state {path}")]
    Optimizer {
        path: PathBuf,
        #[source]
        source: burn::store::RecordError,
    },
    /// A periodic hook (such as a closed-loop evaluation) failed.
    #[error("the periodic hook at step {step}")]
    Hook {
        step: usize,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl TrainError {
    pub(crate) fn state(path: &std::path::Path, reason: impl std::fmt::Display) -> Self {
        Self::State {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        }
    }
}
