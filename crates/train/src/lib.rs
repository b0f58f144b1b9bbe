//! Training: one loop (AdamW, cosine learning rate with warmup, EMA of weights) with progress
//! reporting; synthetic trajectories for tests and the quick job.

pub mod fit;
pub mod lr_schedule;
pub mod synthetic;

pub use fit::{FitConfig, FitReport, fit_low_dim};
pub use lr_schedule::CosineWithWarmup;
pub use synthetic::SyntheticTrajectories;
