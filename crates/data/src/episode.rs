//! Recorded episodes in memory, and what a dataset holds.

use serde::{Deserialize, Serialize};

use crate::{DepthImage, Image};

/// Stereo calibration of one camera of a rectified pair (stored in the feature's `info`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StereoCalibration {
    /// The view this camera belongs to, e.g. `front`.
    pub view: String,
    pub side: crate::lerobot::Side,
    /// Feature key of the other camera of the pair.
    pub pair: String,
    pub baseline_m: f64,
    /// fx, fy, cx, cy in pixels.
    pub intrinsics: [f64; 4],
    /// The right camera's pose in the left camera's frame (4x4, row-major, metres).
    pub left_from_right: [[f64; 4]; 4],
    /// This camera's pose in the world (4x4 row-major, metres, OpenCV axes: x right, y down,
    /// z forward), for cameras fixed in the world; absent for cameras that move (a wrist
    /// camera). Point clouds are fused in this frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world_from_camera: Option<[[f64; 4]; 4]>,
}

impl StereoCalibration {
    /// The calibrated pinhole camera, when its pose in the world is known.
    pub fn pinhole(&self) -> Option<crate::point_cloud::PinholeCamera> {
        Some(crate::point_cloud::PinholeCamera {
            intrinsics: self.intrinsics,
            world_from_camera: self.world_from_camera?,
        })
    }
}

/// How a camera stream's frames are stored in a LeRobot dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ImageStorage {
    /// PNG bytes in the data files' parquet cells (feature dtype `image`; lossless).
    #[default]
    Png,
    /// An mp4 file series per camera (feature dtype `video`; AV1 when we write it).
    Video,
}

impl ImageStorage {
    /// Video when `video` (a `--video` flag), else PNG.
    pub fn video_if(video: bool) -> Self {
        if video { Self::Video } else { Self::Png }
    }
}

/// One camera stream of a dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraSpec {
    /// Feature key, `observation.images.<view>_<side>` (or `observation.depth.<view>_left`).
    pub key: String,
    /// (H, W).
    pub size: [usize; 2],
    pub calibration: Option<StereoCalibration>,
    /// Depth streams are always PNG (16-bit millimetres, lossless).
    pub storage: ImageStorage,
}

/// What every frame of a dataset carries.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSpec {
    pub fps: u32,
    pub robot_type: String,
    pub cameras: Vec<CameraSpec>,
    /// Depth streams, `observation.depth.<view>_left` (empty unless recorded with depth).
    pub depth_cameras: Vec<CameraSpec>,
    pub state_names: Vec<String>,
    pub action_names: Vec<String>,
}

impl DatasetSpec {
    /// This spec with every RGB camera stored as `storage` (depth stays PNG).
    pub fn with_image_storage(mut self, storage: ImageStorage) -> Self {
        for camera in &mut self.cameras {
            camera.storage = storage;
        }
        self
    }

    /// The `<view>` of every stereo pair (`<view>_left` image key), in camera order.
    pub fn stereo_views(&self) -> Vec<String> {
        self.cameras
            .iter()
            .filter_map(|c| crate::lerobot::keys::stereo_view(&c.key).map(str::to_string))
            .collect()
    }
}

/// One time step.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// One image per camera of the spec, in its order.
    pub images: Vec<Image>,
    /// One depth map per depth camera of the spec, in its order.
    pub depths: Vec<DepthImage>,
    pub state: Vec<f32>,
    pub action: Vec<f32>,
    /// Seconds from the episode's start.
    pub timestamp: f32,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// The language instruction.
    pub task: String,
    pub frames: Vec<Frame>,
}
