//! Policies: observation encoding, the diffusion head and the normalizer, put together.
//!
//! - [`DiffusionPolicy`]: an observation encoder ([`encoder`]: StereoPolicy's stereo encoder,
//!   the RGB and Multi-View baselines, or state only) conditioning the Diffusion Policy head.
//! - [`LinearNormalizer`]: min-max normalisation, fitted from data and saved with the policy.

pub mod checkpoint;
pub mod encoder;
pub mod error;
pub mod history;
pub mod normalizer;
pub mod observation;
pub mod param_count;
pub mod policy;

pub use error::PolicyError;
pub use history::{ObsHistory, StepInputs, ViewImages};
pub use normalizer::LinearNormalizer;
pub use observation::{ObsBatch, ViewFrames};
pub use param_count::{ParamCount, count_params};
pub use policy::{DEFAULT_ACTION_STEPS, DiffusionPolicy, PolicyConfig};
