//! The Diffusion Policy head (Chi et al., "Diffusion Policy", RSS 2023).
//!
//! - [`unet`]: `ConditionalUnet1D`, a 1D temporal UNet whose residual blocks are conditioned by
//!   FiLM on the diffusion step embedding and the observation features.
//! - [`scheduler`]: DDPM and DDIM behind one [`NoiseScheduler`] trait, numerically matched to
//!   Hugging Face diffusers (golden fixtures in `tests/fixtures/`).
//! - [`ema`]: the exponential moving average of weights used for rollouts and serving.
//!
//! Shapes follow the project glossary (ARCHITECTURE.md): B batch, T horizon, Da action dim,
//! G global condition dim.

pub mod denoise;
pub mod ema;
pub mod error;
pub mod scheduler;
pub mod unet;

pub use denoise::{GivenNoise, denoising_loss, sample_chunk, sample_chunk_with_noise, sample_chunks_apart};
pub use ema::{EmaConfig, EmaModel};
pub use error::DiffusionError;
pub use scheduler::{
    BetaSchedule, Ddim, Ddpm, NoiseSchedule, NoiseScheduler, PredictionType, SchedulerConfig, SchedulerKind,
    standard_normal,
};
pub use unet::{ConditionalUnet1D, FilmCache, UnetArchitecture, UnetConfig};
