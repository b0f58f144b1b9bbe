//! LeRobot v3 video datasets: datasets LeRobot's own writer made (AV1 and H.264, fixtures from
//! tools/golden/make_lerobot_video_fixtures.py) read frame for frame; our writer's video
//! datasets read back; missing, truncated and mistimed video refused with the file, episode and
//! timestamp named.
#![cfg(feature = "video")]
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::cast::AsArray;
use arrow_array::types::Float64Type;
use arrow_array::{ArrayRef, Float64Array};

use sp_data::lerobot::Side;
use sp_data::lerobot::keys::image_key;
use sp_data::{
    CameraSpec, DatasetSpec, Episode, Frame, Image, ImageStorage, LeRobotDataset, LeRobotWriter,
    StereoMapping,
};

mod common;
use common::{read_parquet, rewrite_parquet, tmp};

const SIZE: usize = 64;
const LENGTHS: [usize; 3] = [6, 9, 7];
const EPISODES_FILE: &str = "meta/episodes/chunk-000/file-000.parquet";

/// The fixture script's `picture`: red and green ramps, blue a level coding (episode, frame,
/// side).
fn picture(episode: usize, frame: usize, side: usize) -> Image {
    let level = (16 + (8 * ((episode * 10 + frame) * 2 + side)) % 224) as u8;
    let mut rgb = Vec::with_capacity(SIZE * SIZE * 3);
    for y in 0..SIZE {
        for x in 0..SIZE {
            rgb.extend([(x * 3) as u8, (y * 3) as u8, level]);
        }
    }
    Image {
        width: SIZE,
        height: SIZE,
        rgb,
    }
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// Largest mean absolute error (over the image) between any frame of `dataset` and the picture
/// it should hold, and the largest error of a frame's blue level (the frame's identity).
fn errors(dataset: &LeRobotDataset) -> (f64, f64) {
    let (mut mean_worst, mut level_worst) = (0.0f64, 0.0f64);
    for (e, episode) in dataset.episodes.iter().enumerate() {
        for (t, frame) in episode.frames.iter().enumerate() {
            for (side, got) in frame.images.iter().enumerate() {
                let want = picture(e, t, side);
                let diff: Vec<f64> = got
                    .rgb
                    .iter()
                    .zip(&want.rgb)
                    .map(|(&a, &b)| f64::from(a.abs_diff(b)))
                    .collect();
                mean_worst = mean_worst.max(diff.iter().sum::<f64>() / diff.len() as f64);
                let blue: f64 = got
                    .rgb
                    .iter()
                    .skip(2)
                    .step_by(3)
                    .map(|&b| f64::from(b))
                    .sum::<f64>()
                    / (SIZE * SIZE) as f64;
                level_worst = level_worst.max((blue - f64::from(want.rgb[2])).abs());
            }
        }
    }
    (mean_worst, level_worst)
}

#[test]
fn datasets_lerobot_wrote_as_av1_and_h264_read_frame_for_frame() {
    for name in ["lerobot-av1", "lerobot-h264"] {
        let dataset = LeRobotDataset::open(&fixture(name), None).unwrap();
        let lengths: Vec<usize> = dataset.episodes.iter().map(|e| e.frames.len()).collect();
        assert_eq!(lengths, LENGTHS, "{name}");
        assert!(
            dataset
                .spec
                .cameras
                .iter()
                .all(|c| c.storage == ImageStorage::Video)
        );
        assert_eq!(dataset.stereo_views(), ["front"]);
        assert_eq!(dataset.episodes[1].frames[2].state, [1.0, 2.0, 0.5]);
        let (mean, level) = errors(&dataset);
        eprintln!("{name}: worst frame mean abs error {mean:.2}, worst blue level error {level:.2}");
        // Codec error on smooth pictures is a few levels; a wrong frame is off by 16 in blue.
        assert!(
            mean < 3.0 && level < 4.0,
            "{name}: mean abs error {mean}, blue level error {level}"
        );
    }
}

/// LeRobot v2.1 (one parquet and one mp4 per episode, jsonl metadata; the fixture is checked by
/// LeRobot's own v2.1-to-v3.0 converter) reads as the v3.0 dataset it was made from.
#[test]
fn a_lerobot_v21_dataset_reads_as_its_v30_original() {
    let v21 = LeRobotDataset::open(&fixture("lerobot-v21"), None).unwrap();
    let v30 = LeRobotDataset::open(&fixture("lerobot-av1"), None).unwrap();
    assert_eq!(v21.info.codebase_version, "v2.1");
    assert_eq!(v21.spec, v30.spec);
    let tasks = |d: &LeRobotDataset| d.episodes.iter().map(|e| e.task.clone()).collect::<Vec<_>>();
    assert_eq!(tasks(&v21), tasks(&v30));
    let lengths: Vec<usize> = v21.episodes.iter().map(|e| e.frames.len()).collect();
    assert_eq!(lengths, LENGTHS);
    assert_eq!(v21.episodes[2].frames[3].state, v30.episodes[2].frames[3].state);
    let (mean, level) = errors(&v21);
    eprintln!(
        "v2.1 (encoded twice): worst frame mean abs error {mean:.2}, worst blue level error {level:.2}"
    );
    assert!(
        mean < 4.0 && level < 4.0,
        "mean abs error {mean}, blue level error {level}"
    );
    let meta = sp_data::lerobot::LeRobotMetadata::read(&fixture("lerobot-v21")).unwrap();
    assert_eq!(meta.episode_lengths, LENGTHS);
}

/// A mapping names the pairs of a dataset LeRobot wrote: here the two cameras swapped into a
/// view `head`, so each row must hold the other camera's picture.
#[test]
fn a_stereo_mapping_renames_the_pairs_of_a_lerobot_dataset() {
    let mut mapping = StereoMapping::default();
    mapping
        .add_flag("view=head,left=observation.images.front_right,right=observation.images.front_left")
        .unwrap();
    let dataset = LeRobotDataset::open_mapped(&fixture("lerobot-av1"), &mapping).unwrap();
    assert_eq!(dataset.stereo_views(), ["head"]);
    let frame = &dataset.episodes[2].frames[4];
    let level = |image: &Image| image.rgb[2];
    assert!(level(&frame.images[0]).abs_diff(level(&picture(2, 4, 1))) < 4);
    assert!(level(&frame.images[1]).abs_diff(level(&picture(2, 4, 0))) < 4);
    let mut missing = StereoMapping::default();
    missing
        .add_flag("left=observation.images.cam_left_high,right=observation.images.cam_right_high")
        .unwrap();
    let e = LeRobotDataset::open_mapped(&fixture("lerobot-av1"), &missing)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("meta/info.json") && e.contains("cam_left_high") && e.contains("no such camera"),
        "{e}"
    );
}

fn spec() -> DatasetSpec {
    let camera = |side| CameraSpec {
        key: image_key("front", side),
        size: [SIZE, SIZE],
        calibration: None,
        storage: ImageStorage::Video,
    };
    DatasetSpec {
        fps: 10,
        robot_type: "test".into(),
        cameras: vec![camera(Side::Left), camera(Side::Right)],
        depth_cameras: Vec::new(),
        state_names: vec!["x".into(), "y".into(), "z".into()],
        action_names: vec!["a".into(), "b".into()],
    }
}

fn episodes() -> Vec<Episode> {
    LENGTHS
        .iter()
        .enumerate()
        .map(|(e, &length)| Episode {
            task: "reach".into(),
            frames: (0..length)
                .map(|t| Frame {
                    images: vec![picture(e, t, 0), picture(e, t, 1)],
                    depths: Vec::new(),
                    state: vec![e as f32, t as f32, 0.5],
                    action: vec![t as f32 * 0.1, -(e as f32)],
                    timestamp: t as f32 / 10.0,
                })
                .collect(),
        })
        .collect()
}

fn write(dir: &Path) -> PathBuf {
    let mut writer = LeRobotWriter::create(&dir.join("ds"), spec()).unwrap();
    for episode in episodes() {
        writer.add_episode(&episode).unwrap();
    }
    writer.finish().unwrap()
}

/// One test writes video, so that encoders never run in two test threads at once (see the lock in
/// `VideoEncoder::create`).
#[test]
fn our_video_datasets_read_back_and_bad_video_is_refused() {
    our_video_datasets_are_lerobots_layout_and_read_back();
    missing_truncated_and_mistimed_video_is_refused_naming_file_episode_and_time();
}

fn our_video_datasets_are_lerobots_layout_and_read_back() {
    let dir = tmp("video-roundtrip");
    let root = write(&dir);
    for camera in ["front_left", "front_right"] {
        assert!(
            root.join(format!(
                "videos/observation.images.{camera}/chunk-000/file-000.mp4"
            ))
            .is_file()
        );
    }
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("meta/info.json")).unwrap()).unwrap();
    let feature = &info["features"]["observation.images.front_left"];
    assert_eq!(feature["dtype"], "video");
    assert_eq!(feature["info"]["video.codec"], "av1");
    let dataset = LeRobotDataset::open(&root, None).unwrap();
    assert_eq!(dataset.spec, spec());
    let lengths: Vec<usize> = dataset.episodes.iter().map(|e| e.frames.len()).collect();
    assert_eq!(lengths, LENGTHS);
    let (mean, level) = errors(&dataset);
    eprintln!("ours (AV1): worst frame mean abs error {mean:.2}, worst blue level error {level:.2}");
    assert!(
        mean < 3.0 && level < 4.0,
        "mean abs error {mean}, blue level error {level}"
    );
    // Episodes follow each other in one file; the data files hold no image columns.
    let starts = column_f64(&root, "videos/observation.images.front_left/from_timestamp");
    assert_eq!(starts, [0.0, 0.6, 1.5]);
}

fn column_f64(root: &Path, key: &str) -> Vec<f64> {
    let batch = read_parquet(&root.join(EPISODES_FILE));
    let column = batch.column_by_name(key).unwrap();
    column.as_primitive::<Float64Type>().values().to_vec()
}

fn missing_truncated_and_mistimed_video_is_refused_naming_file_episode_and_time() {
    let dir = tmp("video-bad");
    let root = write(&dir);
    let left = "videos/observation.images.front_left/chunk-000/file-000.mp4";

    let mistimed = dir.join("mistimed");
    copy_dir(&root, &mistimed);
    let shift: &dyn Fn(&str, &ArrayRef) -> ArrayRef = &|name, column| {
        if name == "videos/observation.images.front_left/from_timestamp" {
            let mut v = column.as_primitive::<Float64Type>().values().to_vec();
            v[2] += 0.05;
            Arc::new(Float64Array::from(v))
        } else {
            column.clone()
        }
    };
    rewrite_parquet(&mistimed, EPISODES_FILE, shift);
    let e = LeRobotDataset::open(&mistimed, None).unwrap_err().to_string();
    assert!(
        e.contains(left) && e.contains("episode 2, frame 0") && e.contains("no frame within 0.0001 s"),
        "{e}"
    );

    let truncated = dir.join("truncated");
    copy_dir(&root, &truncated);
    let bytes = std::fs::read(truncated.join(left)).unwrap();
    std::fs::write(truncated.join(left), &bytes[..bytes.len() / 3]).unwrap();
    let e = LeRobotDataset::open(&truncated, None).unwrap_err().to_string();
    assert!(e.contains(left), "{e}");

    let missing = dir.join("missing");
    copy_dir(&root, &missing);
    std::fs::remove_file(missing.join(left)).unwrap();
    let e = LeRobotDataset::open(&missing, None).unwrap_err().to_string();
    assert!(e.contains(left) && e.contains("video file missing"), "{e}");
}

fn copy_dir(from: &Path, to: &Path) {
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.path().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::create_dir_all(to).unwrap();
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}
