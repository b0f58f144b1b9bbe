//! The Stereo Transformer of StereoPolicy (paper section 3.1, appendix A): per camera view, the
//! left and right token grids go through L layers of [self-attention within each image,
//! cross-attention left<->right with 2D RoPE on queries and keys, MLP], then a readout gives one
//! 128-d vector per view.
//!
//! Shapes: B batch, N tokens per image (h x w grid), d token width, H heads.

pub mod attention;
pub mod error;
mod grid;
pub mod layer;
pub mod position;
pub mod rope;
pub mod transformer;

pub use attention::Attention;
pub use error::StereoError;
pub use layer::StereoLayer;
pub use position::sincos_2d;
pub use rope::{Rope2d, RopeTables, grid_positions};
pub use transformer::{Readout, StereoTransformer, StereoTransformerConfig};
