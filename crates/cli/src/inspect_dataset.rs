//! `stereopolicy inspect dataset PATH`: what a LeRobot dataset holds, from its metadata.

use std::path::Path;

use serde_json::{Value, json};
use sp_data::lerobot::keys::{ACTION, STATE, stereo_view};
use sp_data::lerobot::{LeRobotMetadata, Side};
use sp_data::{CameraSpec, ImageStorage};

/// The dataset at `path` as JSON: format, counts, features, cameras, stereo pairs and stats.
pub fn describe(path: &Path) -> anyhow::Result<Value> {
    #[cfg(feature = "robomimic")]
    if path.is_file() {
        let summary = sp_data::robomimic::summary(path)?;
        let frames: usize = summary.demos.iter().map(|(_, n)| n).sum();
        return Ok(json!({
            "path": path,
            "format": "robomimic HDF5",
            "episodes": summary.demos.len(),
            "frames": frames,
            "summary": summary,
            "stereo_pairs": "robomimic names none: train with --stereo left=OBS_KEY,right=OBS_KEY",
        }));
    }
    let meta = LeRobotMetadata::read(path)?;
    let info = &meta.info;
    let mut lengths = meta.episode_lengths.clone();
    lengths.sort_unstable();
    let features: serde_json::Map<String, Value> = info
        .features
        .iter()
        .map(|(key, f)| (key.clone(), json!({"dtype": f["dtype"], "shape": f["shape"]})))
        .collect();
    let camera = |c: &CameraSpec| {
        let codec = info.features[&c.key]["info"]["video.codec"].clone();
        json!({
            "key": c.key,
            "size_hw": c.size,
            "storage": match c.storage {
                ImageStorage::Png => json!("png"),
                ImageStorage::Video => json!({"video": codec}),
            },
            "calibrated": c.calibration.is_some(),
        })
    };
    let stats: serde_json::Map<String, Value> = [STATE, ACTION]
        .iter()
        .map(|key| {
            let s = meta.stats.as_ref().map(|s| &s[*key]);
            let field = |name: &str| s.map(|s| s[name].clone()).unwrap_or(Value::Null);
            (
                key.to_string(),
                json!({"mean": field("mean"), "std": field("std"), "min": field("min"), "max": field("max")}),
            )
        })
        .collect();
    Ok(json!({
        "path": path,
        "format": format!("LeRobot {}", info.codebase_version),
        "robot_type": info.robot_type,
        "fps": info.fps,
        "episodes": info.total_episodes,
        "frames": info.total_frames,
        "episode_length": lengths.first().map(|&min| json!({
            "min": min,
            "median": lengths[lengths.len() / 2],
            "max": lengths[lengths.len() - 1],
        })),
        "tasks": meta.tasks,
        "features": features,
        "cameras": meta.spec.cameras.iter().map(camera).collect::<Vec<_>>(),
        "depth": meta.spec.depth_cameras.iter().map(camera).collect::<Vec<_>>(),
        "stereo_pairs": stereo_pairs(&meta.spec.cameras),
        "stats": stats,
    }))
}

/// Every `<view>_left` / `<view>_right` pair, with its calibration or the word that it has none.
fn stereo_pairs(cameras: &[CameraSpec]) -> Vec<Value> {
    cameras
        .iter()
        .filter_map(|left| {
            let view = stereo_view(&left.key)?;
            let right_key = sp_data::lerobot::keys::image_key(view, Side::Right);
            let right = cameras.iter().find(|c| c.key == right_key);
            Some(json!({
                "view": view,
                "left": left.key,
                "right": right.map(|c| c.key.clone()),
                "calibration": match &left.calibration {
                    Some(c) => json!({
                        "baseline_m": c.baseline_m,
                        "intrinsics_fx_fy_cx_cy": c.intrinsics,
                        "world_from_camera": c.world_from_camera,
                    }),
                    None => json!("uncalibrated: no info.stereo in the feature; depth-lifting encoders cannot run"),
                },
            }))
        })
        .collect()
}

/// Frames per episode on a dataset's contact sheet.
const SHEET_COLUMNS: usize = 6;

/// A contact sheet of the dataset at `path` into `png`: a labelled row per episode (the first
/// `episodes`), [`SHEET_COLUMNS`] frames evenly spaced from its first to its last, of `camera`
/// (a feature key; None: the first camera).
pub fn write_sheet(path: &Path, episodes: usize, camera: Option<&str>, png: &Path) -> anyhow::Result<()> {
    let dataset = sp_data::Dataset::open(path)?;
    let keys: Vec<&str> = dataset.spec.cameras.iter().map(|c| c.key.as_str()).collect();
    let index = match camera {
        None if keys.is_empty() => anyhow::bail!("{}: the dataset has no camera", path.display()),
        None => 0,
        Some(key) => keys
            .iter()
            .position(|k| *k == key)
            .ok_or_else(|| anyhow::anyhow!("{}: no camera `{key}` (cameras: {keys:?})", path.display()))?,
    };
    let camera = keys[index];
    let rows: Vec<(String, sp_data::Image)> = dataset
        .episodes
        .iter()
        .take(episodes)
        .enumerate()
        .map(|(i, episode)| {
            let last = episode.frames.len().saturating_sub(1);
            let steps: Vec<usize> = (0..SHEET_COLUMNS)
                .map(|k| k * last / (SHEET_COLUMNS - 1))
                .collect();
            let tiles: Vec<sp_data::Image> = steps
                .iter()
                .map(|&t| episode.frames[t].images[index].clone())
                .collect();
            let label = format!("episode {i}, {camera}: steps {steps:?}");
            (label, sp_sim::sheet::contact_sheet(&tiles, SHEET_COLUMNS))
        })
        .collect();
    if rows.is_empty() {
        anyhow::bail!("{}: no episodes for a sheet", path.display());
    }
    crate::figure::labelled_rows(&rows)?.write_png(png)?;
    Ok(())
}
