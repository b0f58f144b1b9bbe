//! Datasets of stereo demonstrations.
//!
//! - [`lerobot`]: the LeRobot v3 layout (PNG-in-parquet images, stereo pairs as
//!   `observation.images.<view>_left` / `_right` with calibration in each feature's `info`),
//!   written atomically and read back with every key, shape and value checked.
//! - [`episode`]: the in-memory form of recorded episodes.
//! - [`fingerprint`]: SHA-256 of a dataset folder, recorded in recipes.
//! - [`stats`]: per-feature statistics (stats.json) and the normaliser ranges.
//! - [`point_cloud`]: depth and calibration to fused, cropped, farthest-point sampled clouds.
//! - `video` (feature `video`): mp4 camera streams decoded and encoded as LeRobot does.
//! - [`stereo_mapping`]: stereo pairs of datasets not written in our key convention, named by
//!   the user (pairs of features, or side-by-side frames split at half width).
//! - `robomimic` (feature `robomimic`): robomimic HDF5 files read into the same [`Dataset`].
//! - [`dataset`]: a dataset in memory, whatever its format on disk.
//! - [`sampler`]: (T, To)-windows over episodes with edge padding, split by episode.

pub mod dataset;
pub mod depth;
pub mod episode;
pub mod error;
pub mod fingerprint;
pub mod image;
pub mod lerobot;
pub mod point_cloud;
#[cfg(feature = "robomimic")]
pub mod robomimic;
pub mod sampler;
pub mod stats;
pub mod stereo_mapping;
#[cfg(feature = "video")]
pub mod video;

pub use dataset::{Dataset, DatasetFormat};
pub use depth::DepthImage;
pub use episode::{CameraSpec, DatasetSpec, Episode, Frame, ImageStorage, StereoCalibration};
pub use error::DataError;
pub use fingerprint::fingerprint;
pub use image::Image;
pub use lerobot::{LeRobotDataset, LeRobotWriter};
pub use sampler::{SequenceSampler, Window};
pub use stereo_mapping::StereoMapping;
