//! Policies: observation encoding, the diffusion head and the normalizer, put together.
//!
//! - [`LowDimPolicy`]: a diffusion policy conditioned on state vectors (Diffusion Policy's
//!   low-dim variant); the image encoders of the paper plug in as observation encoders.
//! - [`LinearNormalizer`]: min-max normalisation, fitted from data and saved with the policy.

pub mod checkpoint;
pub mod error;
pub mod low_dim;
pub mod normalizer;

pub use error::PolicyError;
pub use low_dim::{LowDimPolicy, LowDimPolicyConfig};
pub use normalizer::LinearNormalizer;
