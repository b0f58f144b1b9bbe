//! The LeRobot v3.0 dataset layout (lerobot 0.6.x):
//!
//! ```text
//! meta/info.json                          codebase_version "v3.0", fps, features, counts
//! meta/stats.json                         per-feature min/max/mean/std/count (+ quantiles)
//! meta/tasks.parquet                      task_index, with the task string as the pandas index
//! meta/episodes/chunk-000/file-000.parquet  episode_index, tasks, length, index ranges, file ids
//! data/chunk-000/file-000.parquet         one row per frame, many episodes per file
//! ```
//!
//! Images are PNG bytes in parquet (`struct {bytes, path}`); stereo pairs are two camera
//! features `observation.images.<view>_left` and `_right` whose `info.stereo` holds the
//! calibration ([`crate::StereoCalibration`]).

pub mod keys;
mod reader;
mod schema;
#[cfg(feature = "video")]
mod video_frames;
#[cfg(feature = "video")]
mod video_writer;
mod writer;

pub use keys::Side;
pub use reader::{LeRobotDataset, LeRobotMetadata};
pub use schema::{CODEBASE_VERSION, Info};
pub use writer::LeRobotWriter;
