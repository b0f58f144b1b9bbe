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
//! Images are PNG bytes in parquet (`struct {bytes, path}`), or, for `video` features, mp4 files
//! `videos/<key>/chunk-000/file-000.mp4` holding many episodes each (meta/episodes gives each
//! episode's file and `from_timestamp`); stereo pairs are two camera features
//! `observation.images.<view>_left` and `_right` whose `info.stereo` holds the calibration
//! ([`crate::StereoCalibration`]).
//!
//! The reader also reads LeRobot v2.1: `data/chunk-000/episode_000000.parquet` per episode,
//! meta/episodes.jsonl and meta/tasks.jsonl, one video file per episode and camera
//! (`videos/chunk-000/<key>/episode_000000.mp4`, timestamps from 0).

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
pub use schema::{CODEBASE_VERSION, Info, V21};
pub use writer::LeRobotWriter;
