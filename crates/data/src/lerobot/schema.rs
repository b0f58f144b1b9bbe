//! meta/info.json, and the parquet column layout shared by the reader and the writer.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::{CameraSpec, DatasetSpec, ImageStorage};

pub use super::keys::{ACTION, DEPTH_PREFIX, STATE};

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

/// Camera specs (RGB image features, sorted by key) of an info.json's features: every 3-channel
/// `image` or `video` feature outside [`DEPTH_PREFIX`] (`observation.images.*` in our convention;
/// other datasets also use `observation.image` and the like). Image features of other channel
/// counts (a grey or depth camera under another name) are not cameras and are left out.
pub fn cameras(features: &BTreeMap<String, Value>) -> Result<Vec<CameraSpec>, String> {
    streams(features, |key| !key.starts_with(DEPTH_PREFIX), 3, false)
}

/// Depth stream specs (sorted by key) of an info.json's features.
pub fn depth_cameras(features: &BTreeMap<String, Value>) -> Result<Vec<CameraSpec>, String> {
    streams(features, |key| key.starts_with(DEPTH_PREFIX), 1, true)
}

/// Image features whose key `accept`s with `channels` channels; with `strict`, an accepted
/// feature of another channel count is an error, else it is skipped.
fn streams(
    features: &BTreeMap<String, Value>,
    accept: impl Fn(&str) -> bool,
    channels: usize,
    strict: bool,
) -> Result<Vec<CameraSpec>, String> {
    let mut cameras = Vec::new();
    for (key, feature) in features {
        let dtype = feature["dtype"].as_str().unwrap_or_default();
        if !(accept(key) && (dtype == "image" || dtype == "video")) {
            continue;
        }
        let (size, c) = image_shape(key, feature)?;
        if c != channels {
            if strict {
                return Err(format!("`{key}` has {c} channels, expected {channels}"));
            }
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
        let calibration = match feature.get("info").and_then(|i| i.get("stereo")) {
            Some(s) => {
                Some(serde_json::from_value(s.clone()).map_err(|e| format!("`{key}`.info.stereo: {e}"))?)
            }
            None => None,
        };
        cameras.push(CameraSpec {
            key: key.clone(),
            size,
            calibration,
            storage,
        });
    }
    Ok(cameras)
}

/// ((H, W), C) of an image feature: `shape` is [H, W, C], or [C, H, W] when `names` starts with
/// a channel axis (some older LeRobot datasets).
fn image_shape(key: &str, feature: &Value) -> Result<([usize; 2], usize), String> {
    let shape: Vec<usize> =
        serde_json::from_value(feature["shape"].clone()).map_err(|e| format!("`{key}`.shape: {e}"))?;
    let [a, b, c] = shape[..] else {
        return Err(format!("`{key}`.shape {shape:?} is not [H, W, C]"));
    };
    let channels_first = feature["names"][0]
        .as_str()
        .is_some_and(|n| n.starts_with("channel"));
    Ok(if channels_first { ([b, c], a) } else { ([a, b], c) })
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Other datasets' image features: `observation.image`, a grey camera (not read), a [C, H, W]
    /// shape with channel-first names; a depth stream of ours with 3 channels is an error.
    #[test]
    fn cameras_are_the_three_channel_image_features_wherever_they_are_named() {
        let features: BTreeMap<String, Value> = serde_json::from_value(json!({
            "observation.image": {"dtype": "video", "shape": [96, 128, 3], "names": ["height", "width", "channel"]},
            "observation.images.gray": {"dtype": "image", "shape": [96, 128, 1], "names": ["height", "width", "channel"]},
            "observation.images.top": {"dtype": "image", "shape": [3, 48, 64], "names": ["channels", "height", "width"]},
            "observation.state": {"dtype": "float32", "shape": [2], "names": null},
        }))
        .unwrap_or_default();
        let cameras = cameras(&features).expect("cameras");
        let found: Vec<(&str, [usize; 2])> = cameras.iter().map(|c| (c.key.as_str(), c.size)).collect();
        assert_eq!(
            found,
            [
                ("observation.image", [96, 128]),
                ("observation.images.top", [48, 64])
            ]
        );
        let depth: BTreeMap<String, Value> = serde_json::from_value(json!({
            "observation.depth.front_left": {"dtype": "image", "shape": [8, 8, 3], "names": null},
        }))
        .unwrap_or_default();
        assert!(
            depth_cameras(&depth)
                .unwrap_err()
                .contains("has 3 channels, expected 1")
        );
    }
}
