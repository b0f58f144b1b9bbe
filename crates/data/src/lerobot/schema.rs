//! meta/info.json, and the parquet column layout shared by the reader and the writer.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::{CameraSpec, DatasetSpec, ImageStorage};

pub use super::keys::{ACTION, DEPTH_PREFIX, IMAGE_PREFIX, STATE};

/// What our writer writes; the reader reads it and [`V21`].
pub const CODEBASE_VERSION: &str = "v3.0";
/// LeRobot v2.1: one parquet file per episode, jsonl metadata, one video file per episode.
pub const V21: &str = "v2.1";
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
        let video = camera.storage == ImageStorage::Video;
        let mut feature = json!({
            "dtype": if video { "video" } else { "image" },
            "shape": [h, w, channels],
            "names": ["height", "width", "channels"],
        });
        let mut info = serde_json::Map::new();
        if video {
            // The fields LeRobot's writer puts in a video feature's info.
            for (k, v) in [
                ("video.height", json!(h)),
                ("video.width", json!(w)),
                ("video.codec", json!("av1")),
                ("video.pix_fmt", json!("yuv420p")),
                ("video.is_depth_map", json!(false)),
                ("video.fps", json!(spec.fps)),
                ("video.channels", json!(channels)),
                ("has_audio", json!(false)),
            ] {
                info.insert(k.into(), v);
            }
        }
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
        let storage = if dtype == "video" {
            ImageStorage::Video
        } else {
            ImageStorage::Png
        };
        if storage == ImageStorage::Video && channels != 3 {
            return Err(format!(
                "`{key}` is a depth stream stored as video; depth must be lossless 16-bit PNG"
            ));
        }
        if storage == ImageStorage::Video && !cfg!(feature = "video") {
            return Err(format!(
                "`{key}` is stored as video; this build has no video support (build with the `video` feature)"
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
            storage,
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

/// A path template of info.json (`data_path`, `video_path`: Python format fields `{name}` and
/// `{name:0Nd}`) filled with `fields`; a field the template names but `fields` lacks is an error.
#[cfg_attr(not(feature = "video"), allow(dead_code))]
pub fn fill_path(template: &str, fields: &[(&str, &str)]) -> Result<String, String> {
    let mut out = String::new();
    let mut rest = template;
    while let Some(open) = rest.find('{') {
        out.push_str(&rest[..open]);
        let close = rest[open..]
            .find('}')
            .ok_or_else(|| format!("template {template:?} has an unclosed `{{`"))?;
        let field = &rest[open + 1..open + close];
        let (name, spec) = field.split_once(':').unwrap_or((field, ""));
        let value = fields
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, v)| *v)
            .ok_or_else(|| {
                format!("template {template:?} names `{name}`, which this reader does not know")
            })?;
        let width = spec
            .strip_prefix('0')
            .and_then(|s| s.strip_suffix('d'))
            .map(|w| {
                w.parse::<usize>()
                    .map_err(|_| format!("template {template:?}: format `{spec}`"))
            })
            .transpose()?;
        match width {
            Some(width) => out.push_str(&format!("{value:0>width$}")),
            None if spec.is_empty() || spec == "d" => out.push_str(value),
            None => return Err(format!("template {template:?}: format `{spec}` is not supported")),
        }
        rest = &rest[open + close + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// `videos/<key>/chunk-XXX/file-YYY.mp4`, as [`VIDEO_PATH`] fills it.
#[cfg_attr(not(feature = "video"), allow(dead_code))]
pub fn video_file(key: &str, chunk: usize, file: usize) -> String {
    format!("videos/{key}/chunk-{chunk:03}/file-{file:03}.mp4")
}

/// `meta/episodes/chunk-XXX/file-YYY.parquet`
pub fn episodes_file(chunk: usize, file: usize) -> String {
    format!("meta/episodes/chunk-{chunk:03}/file-{file:03}.parquet")
}
