//! LeRobot v3 round trip, and bad datasets refused with the file and key named.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::path::Path;

use arrow_array::cast::AsArray;
use arrow_array::types::{Float32Type, Int64Type};
use arrow_array::{ArrayRef, FixedSizeListArray, Float32Array, Int64Array};

use sp_data::lerobot::Side;
use sp_data::lerobot::keys::image_key;
use sp_data::{
    CameraSpec, DatasetSpec, DepthImage, Episode, Frame, Image, LeRobotDataset, LeRobotWriter,
    StereoCalibration,
};

mod common;
use common::{ColumnEdit, rewrite_parquet, tmp};

const DATA_FILE: &str = "data/chunk-000/file-000.parquet";
const DEPTH_KEY: &str = "observation.depth.front_left";

fn spec() -> DatasetSpec {
    let calibration = |side: Side, pair: &str| StereoCalibration {
        view: "front".into(),
        side,
        pair: pair.into(),
        baseline_m: 0.06,
        intrinsics: [77.0, 77.0, 16.0, 12.0],
        left_from_right: [
            [1.0, 0.0, 0.0, 0.06],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        // Stored for a fixed camera, round-tripped through the feature's `info`.
        world_from_camera: Some([
            [1.0, 0.0, 0.0, 0.1],
            [0.0, -1.0, 0.0, 0.0],
            [0.0, 0.0, -1.0, 1.0],
            [0.0, 0.0, 0.0, 1.0],
        ]),
    };
    let (l, r) = (image_key("front", Side::Left), image_key("front", Side::Right));
    DatasetSpec {
        fps: 10,
        robot_type: "test".into(),
        cameras: vec![
            CameraSpec {
                key: l.clone(),
                size: [24, 32],
                calibration: Some(calibration(Side::Left, &r)),
                storage: Default::default(),
            },
            CameraSpec {
                key: r.clone(),
                size: [24, 32],
                calibration: Some(calibration(Side::Right, &l)),
                storage: Default::default(),
            },
        ],
        depth_cameras: vec![CameraSpec {
            key: DEPTH_KEY.into(),
            size: [24, 32],
            calibration: Some(calibration(Side::Left, &r)),
            storage: Default::default(),
        }],
        state_names: vec!["a".into(), "b".into(), "c".into()],
        action_names: vec!["x".into(), "y".into()],
    }
}

fn episode(seed: usize, len: usize) -> Episode {
    let image = |k: usize| Image {
        width: 32,
        height: 24,
        rgb: (0..24 * 32 * 3).map(|i| ((i * 7 + k * 31) % 251) as u8).collect(),
    };
    Episode {
        task: if seed.is_multiple_of(2) {
            "reach".into()
        } else {
            "pick".into()
        },
        frames: (0..len)
            .map(|t| Frame {
                images: vec![image(seed * 100 + t), image(seed * 100 + t + 50)],
                // Millimetres 0 (no return) .. 1999, different in every frame.
                depths: vec![DepthImage {
                    width: 32,
                    height: 24,
                    millimetres: (0..24 * 32)
                        .map(|i| ((i * 13 + seed * 7 + t) % 2000) as u16)
                        .collect(),
                }],
                state: vec![seed as f32, t as f32, 0.5],
                action: vec![t as f32 * 0.1, -(seed as f32)],
                timestamp: t as f32 / 10.0,
            })
            .collect(),
    }
}

fn write(dir: &Path, episodes: &[Episode]) -> std::path::PathBuf {
    let mut w = LeRobotWriter::create(&dir.join("ds"), spec()).unwrap();
    for e in episodes {
        w.add_episode(e).unwrap();
    }
    w.finish().unwrap()
}

#[test]
fn a_written_dataset_reads_back_identically() {
    let dir = tmp("roundtrip");
    let episodes: Vec<Episode> = (0..3).map(|s| episode(s, 4 + s)).collect();
    let root = write(&dir, &episodes);
    for file in [
        "meta/info.json",
        "meta/stats.json",
        "meta/tasks.parquet",
        "meta/episodes/chunk-000/file-000.parquet",
        "data/chunk-000/file-000.parquet",
    ] {
        assert!(root.join(file).exists(), "{file}");
    }
    let ds = LeRobotDataset::open(&root, None).unwrap();
    assert_eq!(ds.spec, spec());
    assert_eq!(ds.episodes, episodes);
    assert_eq!(ds.info.total_frames, 15);
    assert_eq!(ds.info.codebase_version, "v3.0");
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("meta/stats.json")).unwrap()).unwrap();
    assert_eq!(stats["action"]["max"][0].as_f64().unwrap(), 0.5f32 as f64);
    assert_eq!(
        stats["observation.images.front_left"]["mean"]
            .as_array()
            .unwrap()
            .len(),
        3
    );
    // Depth: one channel, in metres, with its unit recorded beside the calibration.
    assert_eq!(stats[DEPTH_KEY]["mean"].as_array().unwrap().len(), 1);
    assert_eq!(stats[DEPTH_KEY]["max"][0][0][0].as_f64().unwrap(), 1.999);
    assert_eq!(stats[DEPTH_KEY]["min"][0][0][0].as_f64().unwrap(), 0.001);
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("meta/info.json")).unwrap()).unwrap();
    let depth = &info["features"][DEPTH_KEY];
    assert_eq!(depth["shape"], serde_json::json!([24, 32, 1]));
    assert_eq!(depth["dtype"], "image");
    assert_eq!(depth["info"]["depth"]["unit"], "mm");
    // Only the asked cameras, in the asked order (and no depth unless asked).
    let (l, r) = (image_key("front", Side::Left), image_key("front", Side::Right));
    let right_only = LeRobotDataset::open(&root, Some(std::slice::from_ref(&r))).unwrap();
    assert_eq!(
        right_only.episodes[1].frames[2].images[0],
        episodes[1].frames[2].images[1]
    );
    assert!(right_only.spec.depth_cameras.is_empty() && right_only.episodes[1].frames[2].depths.is_empty());
    let depth_only = LeRobotDataset::open(&root, Some(&[DEPTH_KEY.into()])).unwrap();
    assert_eq!(
        depth_only.episodes[2].frames[3].depths,
        episodes[2].frames[3].depths
    );
    let err = LeRobotDataset::open(&root, Some(&[l, "observation.images.wrist_left".into()]))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("observation.images.wrist_left") && err.contains("info.json"),
        "{err}"
    );
}

#[test]
fn bad_episodes_are_refused_before_anything_is_written() {
    let dir = tmp("bad");
    let mut w = LeRobotWriter::create(&dir.join("ds"), spec()).unwrap();
    let mut nan = episode(0, 3);
    nan.frames[1].action[1] = f32::NAN;
    let err = w.add_episode(&nan).unwrap_err().to_string();
    assert!(
        err.contains("action") && err.contains("NaN") && err.contains("frame 1"),
        "{err}"
    );
    let mut small = episode(0, 3);
    small.frames[0].images[1].width = 16;
    let err = w.add_episode(&small).unwrap_err().to_string();
    assert!(err.contains("front_right"), "{err}");
    let mut no_depth = episode(0, 3);
    no_depth.frames[1].depths.clear();
    let err = w.add_episode(&no_depth).unwrap_err().to_string();
    assert!(err.contains("0 depth maps for 1 depth cameras"), "{err}");
    let mut missing = episode(0, 3);
    missing.frames[2].images.pop();
    assert!(
        w.add_episode(&missing)
            .unwrap_err()
            .to_string()
            .contains("1 images for 2 cameras")
    );
}

#[test]
fn an_unfinished_write_leaves_no_dataset_and_an_existing_one_is_not_overwritten() {
    let dir = tmp("atomic");
    let mut w = LeRobotWriter::create(&dir.join("ds"), spec()).unwrap();
    w.add_episode(&episode(0, 3)).unwrap();
    drop(w); // killed before finish
    assert!(!dir.join("ds").exists());
    assert!(LeRobotDataset::open(&dir.join("ds"), None).is_err());
    write(&dir, &[episode(1, 2)]);
    let err = LeRobotWriter::create(&dir.join("ds"), spec())
        .unwrap_err()
        .to_string();
    assert!(err.contains("already exists"), "{err}");
}

#[test]
fn a_corrupt_data_file_or_info_names_the_file() {
    let dir = tmp("corrupt");
    let root = write(&dir, &[episode(0, 3)]);
    let data = root.join("data/chunk-000/file-000.parquet");
    let bytes = std::fs::read(&data).unwrap();
    std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
    let err = LeRobotDataset::open(&root, None).unwrap_err().to_string();
    assert!(err.contains("file-000.parquet"), "{err}");

    let version_dir = tmp("version");
    let root = write(&version_dir, &[episode(0, 3)]);
    let info = root.join("meta/info.json");
    let text = std::fs::read_to_string(&info)
        .unwrap()
        .replace("\"v3.0\"", "\"v1.6\"");
    std::fs::write(&info, text).unwrap();
    let err = LeRobotDataset::open(&root, None).unwrap_err().to_string();
    assert!(
        err.contains("codebase_version") && err.contains("info.json"),
        "{err}"
    );
}

/// An int64 column with row `row` set to `value`.
fn int_with(column: &ArrayRef, row: usize, value: i64) -> ArrayRef {
    let mut values = column.as_primitive::<Int64Type>().values().to_vec();
    values[row] = value;
    std::sync::Arc::new(Int64Array::from(values))
}

/// Bad rows are refused naming the column, the row of the file (beyond the reader's first
/// batch of 1024) and the episode: nulls, frames out of order, timestamps off `frame_index /
/// fps`, task indices that name no task.
#[test]
fn bad_rows_are_refused_naming_column_file_row_and_episode() {
    // 3 episodes of 500 frames: rows 0..1500, so row 1200 lies in the second batch.
    let episodes: Vec<Episode> = (0..3).map(|s| episode(s, 500)).collect();
    let cases: Vec<(&str, Box<ColumnEdit>, &[&str])> = vec![
        (
            "frame out of order",
            Box::new(|name, c| {
                if name == "frame_index" {
                    int_with(c, 1200, 7)
                } else {
                    c.clone()
                }
            }),
            &["frame_index", "row 1200", "episode 2", "expected 200"],
        ),
        (
            "task out of range",
            Box::new(|name, c| {
                if name == "task_index" {
                    int_with(c, 1000, 9)
                } else {
                    c.clone()
                }
            }),
            &["task_index", "row 1000", "episode 2", "is 9"],
        ),
        (
            "timestamp off",
            Box::new(|name, c| {
                if name != "timestamp" {
                    return c.clone();
                }
                let mut values = c.as_primitive::<Float32Type>().values().to_vec();
                values[1100] += 0.01;
                std::sync::Arc::new(Float32Array::from(values))
            }),
            &["timestamp", "row 1100", "episode 2", "frame 100"],
        ),
        (
            "null state value",
            Box::new(|name, c| {
                if name != "observation.state" {
                    return c.clone();
                }
                let list = c.as_fixed_size_list();
                let mut values: Vec<Option<f32>> =
                    list.values().as_primitive::<Float32Type>().iter().collect();
                values[1300 * 3 + 1] = None;
                let item = std::sync::Arc::new(arrow_schema::Field::new(
                    "item",
                    arrow_schema::DataType::Float32,
                    true,
                ));
                std::sync::Arc::new(
                    FixedSizeListArray::try_new(
                        item,
                        3,
                        std::sync::Arc::new(Float32Array::from(values)),
                        None,
                    )
                    .unwrap(),
                )
            }),
            &["observation.state", "row 1300, dimension 1 is null"],
        ),
        (
            "null timestamp",
            Box::new(|name, c| {
                if name != "timestamp" {
                    return c.clone();
                }
                let mut values: Vec<Option<f32>> = c.as_primitive::<Float32Type>().iter().collect();
                values[1400] = None;
                std::sync::Arc::new(Float32Array::from(values))
            }),
            &["timestamp", "row 1400 is null"],
        ),
    ];
    for (name, edit, needles) in cases {
        let dir = tmp(&format!("bad-rows-{}", name.replace(' ', "-")));
        let root = write(&dir, &episodes);
        rewrite_parquet(&root, DATA_FILE, edit.as_ref());
        let err = LeRobotDataset::open(&root, None).unwrap_err().to_string();
        for needle in needles {
            assert!(err.contains(needle), "{name}: `{err}` should mention `{needle}`");
        }
    }
    // Unedited, the same data reads.
    let dir = tmp("bad-rows-none");
    let root = write(&dir, &episodes);
    rewrite_parquet(&root, DATA_FILE, &|_, c| c.clone());
    assert_eq!(LeRobotDataset::open(&root, None).unwrap().episodes.len(), 3);
}
