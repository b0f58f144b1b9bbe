//! Policies: observation encoding, the diffusion head and the normalizer, put together.
//!
//! - [`DiffusionPolicy`]: an observation encoder ([`encoder`]: StereoPolicy's stereo encoder,
//!   the RGB, Multi-View, RGB-D and point-cloud baselines, or state only) conditioning the
//!   Diffusion Policy head.
//! - [`LinearNormalizer`]: min-max normalisation, fitted from data and saved with the policy.

pub mod checkpoint;
pub mod config;
pub mod encoder;
pub mod error;
pub mod history;
pub mod normalizer;
pub mod observation;
pub mod param_count;
pub mod policy;
pub mod training;

pub use config::{DEFAULT_ACTION_STEPS, DataShape, PolicyConfig, PolicyPreset};
pub use error::PolicyError;
pub use history::{ObsHistory, StepInputs, ViewImages};
pub use normalizer::LinearNormalizer;
pub use observation::{ObsBatch, Sides, ViewFrames};
pub use param_count::{ParamCount, count_params};
pub use policy::DiffusionPolicy;
pub use training::TrainingConfig;
