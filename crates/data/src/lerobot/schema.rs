//! meta/info.json, and the parquet column layout shared by the reader and the writer.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::{CameraSpec, DatasetSpec};

pub use super::keys::{ACTION, DEPTH_PREFIX, IMAGE_PREFIX, STATE};

pub const CODEBASE_VERSION: &str = "v3.0";
pub const DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
pub const VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";

/// meta/info.json. Unknown keys are kept.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Info {
    pub codebase_version: String,
    #[serde(default)]
    pub robot_type: Option<String>,
    pub total_episodes: usize,
    pub total_frames: usize,
    pub total_tasks: usize,
    #[serde(default = "default_chunks_size")]
    pub chunks_size: usize,
    #[serde(default = "default_data_mb")]
    pub data_files_size_in_mb: usize,
    #[serde(default = "default_video_mb")]
    pub video_files_size_in_mb: usize,
    pub fps: u32,
    #[serde(default)]
    pub splits: BTreeMap<String, String>,
    pub data_path: String,
    #[serde(default)]
    pub video_path: Option<String>,
    pub features: BTreeMap<String, Value>,
    #[serde(flatten)]
    pub extra: BTreeMap<String, Value>,
}

fn default_chunks_size() -> usize {
    1000
}
fn default_data_mb() -> usize {
    100
}
fn default_video_mb() -> usize {
    200
}

fn scalar(dtype: &str) -> Value {
    json!({"dtype": dtype, "shape": [1], "names": null})
}

/// The `features` of info.json for a spec.
pub fn features(spec: &DatasetSpec) -> BTreeMap<String, Value> {
    let mut f = BTreeMap::new();
    let streams = spec
        .cameras
        .iter()
        .map(|c| (c, 3))
        .chain(spec.depth_cameras.iter().map(|c| (c, 1)));
    for (camera, channels) in streams {
        let [h, w] = camera.size;
        let mut feature = json!({
            "dtype": "image",
            "shape": [h, w, channels],
            "names": ["height", "width", "channels"],
        });
        let mut info = serde_json::Map::new();
        if let Some(c) = &camera.calibration {
            info.insert("stereo".into(), json!(c));
        }
        if channels == 1 {
            info.insert(
                "depth".into(),
                json!({"unit": "mm", "scale_m": crate::depth::DEPTH_SCALE_M, "no_return": 0}),
            );
        }
        if !info.is_empty() {
            feature["info"] = Value::Object(info);
        }
        f.insert(camera.key.clone(), feature);
    }
    let vector = |names: &[String]| json!({"dtype": "float32", "shape": [names.len()], "names": names});
    f.insert(STATE.into(), vector(&spec.state_names));
    f.insert(ACTION.into(), vector(&spec.action_names));
    f.insert("timestamp".into(), scalar("float32"));
    for key in ["frame_index", "episode_index", "index", "task_index"] {
        f.insert(key.into(), scalar("int64"));
    }
    f
}

/// Camera specs (RGB image features, sorted by key) of an info.json's features.
pub fn cameras(features: &BTreeMap<String, Value>) -> Result<Vec<CameraSpec>, String> {
    streams(features, IMAGE_PREFIX, 3)
}

/// Depth stream specs (sorted by key) of an info.json's features.
pub fn depth_cameras(features: &BTreeMap<String, Value>) -> Result<Vec<CameraSpec>, String> {
    streams(features, DEPTH_PREFIX, 1)
}

/// Image features under `prefix` with `channels` channels.
fn streams(
    features: &BTreeMap<String, Value>,
    prefix: &str,
    channels: usize,
) -> Result<Vec<CameraSpec>, String> {
    let mut cameras = Vec::new();
    for (key, feature) in features {
        let dtype = feature["dtype"].as_str().unwrap_or_default();
        if !(key.starts_with(prefix) && (dtype == "image" || dtype == "video")) {
            continue;
        }
        if dtype == "video" {
            return Err(format!(
                "`{key}` is stored as video; this build reads PNG-in-parquet images only (re-encode with `image` dtype)"
            ));
        }
        let shape: Vec<usize> =
            serde_json::from_value(feature["shape"].clone()).map_err(|e| format!("`{key}`.shape: {e}"))?;
        let [h, w, c] = shape[..] else {
            return Err(format!("`{key}`.shape {shape:?} is not [H, W, C]"));
        };
        if c != channels {
            return Err(format!("`{key}` has {c} channels, expected {channels}"));
        }
        let calibration = match feature.get("info").and_then(|i| i.get("stereo")) {
            Some(s) => {
                Some(serde_json::from_value(s.clone()).map_err(|e| format!("`{key}`.info.stereo: {e}"))?)
            }
            None => None,
        };
        cameras.push(CameraSpec {
            key: key.clone(),
            size: [h, w],
            calibration,
        });
    }
    Ok(cameras)
}

/// Names of a vector feature (`names` may be a list, or absent).
pub fn vector_names(features: &BTreeMap<String, Value>, key: &str) -> Result<Vec<String>, String> {
    let feature = features.get(key).ok_or_else(|| format!("no feature `{key}`"))?;
    let shape: Vec<usize> =
        serde_json::from_value(feature["shape"].clone()).map_err(|e| format!("`{key}`.shape: {e}"))?;
    let [n] = shape[..] else {
        return Err(format!("`{key}`.shape {shape:?} is not a vector"));
    };
    Ok(match &feature["names"] {
        Value::Array(names) if names.len() == n => names
            .iter()
            .map(|v| v.as_str().map_or_else(|| v.to_string(), str::to_string))
            .collect(),
        _ => (0..n).map(|i| format!("{key}_{i}")).collect(),
    })
}

/// `data/chunk-XXX/file-YYY.parquet`
pub fn data_file(chunk: usize, file: usize) -> String {
    format!("data/chunk-{chunk:03}/file-{file:03}.parquet")
}

/// `meta/episodes/chunk-XXX/file-YYY.parquet`
pub fn episodes_file(chunk: usize, file: usize) -> String {
    format!("meta/episodes/chunk-{chunk:03}/file-{file:03}.parquet")
}
