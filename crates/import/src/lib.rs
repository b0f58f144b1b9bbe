//! Policies trained elsewhere, turned into our checkpoint format so that `eval` and `serve` run
//! them without Python.
//!
//! - [`lerobot`]: a LeRobot `DiffusionPolicy` (`config.json`, `model.safetensors` and the
//!   normalisation statistics of its pre- and post-processor). Its network is the one our `rgb`
//!   variant builds; what differs (pixel normalisation, the order of the condition, a shared
//!   camera encoder, min-max of constant dimensions) is translated exactly, and what we cannot
//!   run is refused by name.

pub mod error;
pub mod lerobot;
pub mod provenance;
mod tensors;

pub use error::ImportError;
pub use lerobot::{LeRobotImport, import_lerobot};
pub use provenance::Provenance;
