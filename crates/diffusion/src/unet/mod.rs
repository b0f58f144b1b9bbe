//! `ConditionalUnet1D`: the temporal UNet of Diffusion Policy.
//!
//! Input: a noisy action chunk (B, T, Da), the diffusion timestep (B) and the global condition
//! (B, G) (observation features of To steps concatenated). Output: the predicted noise (B, T, Da).
//! Architecture, exactly the reference `diffusion_policy/model/diffusion/conditional_unet1d.py`:
//! sinusoidal step embedding -> MLP; down levels of two FiLM residual blocks and a stride-2
//! conv (none at the last level); two mid blocks; up levels that concatenate the skip, run two
//! blocks and upsample with a transposed conv; a final Conv1dBlock and a 1x1 conv to Da.

mod blocks;
mod config;
mod conv_gemm;
mod import;
mod model;
mod step_embedding;

pub use blocks::{Conv1dBlock, FilmResidualBlock};
pub use config::{UnetArchitecture, UnetConfig};
pub use import::REFERENCE_KEY_RULES;
pub use model::{ConditionalUnet1D, FilmCache, UnetParamCounts};
pub use step_embedding::{StepEncoder, sinusoidal_embedding};
