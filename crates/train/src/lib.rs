//! Training: one loop (AdamW, cosine learning rate with warmup, EMA of weights) with progress
//! reporting; synthetic trajectories for tests and the quick job.

pub mod data_parallel;
pub mod dataset;
pub mod fit;
pub mod lr_schedule;
pub mod synthetic;

pub use dataset::DatasetSource;
pub use fit::{BatchSource, Checkpointing, FitConfig, FitHooks, FitReport, Periodic, fit};
pub use lr_schedule::CosineWithWarmup;
pub use synthetic::SyntheticTrajectories;
