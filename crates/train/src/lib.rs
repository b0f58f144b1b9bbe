//! Training: one loop (AdamW, cosine learning rate with warmup, EMA of weights) with progress
//! reporting; synthetic trajectories for tests and the quick job.

pub mod data_parallel;
pub mod dataset;
pub mod error;
pub mod fit;
pub mod lr_schedule;
pub mod source;
pub mod synthetic;

pub use dataset::DatasetSource;
pub use error::TrainError;
pub use fit::{Checkpointing, FitConfig, FitHooks, FitReport, HookError, Periodic, fit};
pub use lr_schedule::CosineWithWarmup;
pub use source::BatchSource;
pub use synthetic::SyntheticTrajectories;
