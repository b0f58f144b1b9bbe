//! Training: one loop (AdamW, cosine learning rate with warmup, EMA of weights) with progress
//! reporting; synthetic trajectories for tests and the quick job.

pub mod dataset;
pub mod fit;
pub mod lr_schedule;
pub mod synthetic;

pub use dataset::DatasetSource;
pub use fit::{BatchSource, Checkpointing, FitConfig, FitReport, fit};
pub use lr_schedule::CosineWithWarmup;
pub use synthetic::SyntheticTrajectories;
