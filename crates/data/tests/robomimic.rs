//! robomimic HDF5 files (fixtures from tools/golden/make_robomimic_fixtures.py, written by h5py
//! in robomimic's layout): demos in numeric order, images as stored (upright), the stereo pair named
//! by a mapping, and bad files refused with the file, demo and key named.
#![cfg(feature = "robomimic")]
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::path::{Path, PathBuf};

use sp_data::{Dataset, DatasetFormat, StereoMapping};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn mapping() -> StereoMapping {
    let mut m = StereoMapping::default();
    m.add_flag("view=agentview,left=agentview_left_image,right=agentview_right_image")
        .unwrap();
    m
}

#[test]
fn a_robomimic_file_reads_as_a_stereo_dataset() {
    let dataset = Dataset::open_mapped(&fixture("robomimic-stereo.hdf5"), &mapping()).unwrap();
    assert_eq!(dataset.format, DatasetFormat::Robomimic);
    assert_eq!(dataset.spec.fps, 20);
    assert_eq!(dataset.spec.robot_type, "Panda");
    assert_eq!(dataset.stereo_views(), ["agentview"]);
    assert_eq!(dataset.spec.cameras[0].size, [16, 24]);
    assert_eq!(dataset.spec.state_names.len(), 9);
    assert_eq!(dataset.spec.action_names.len(), 7);
    // demo_0, demo_1, demo_10 in numeric order.
    let lengths: Vec<usize> = dataset.episodes.iter().map(|e| e.frames.len()).collect();
    assert_eq!(lengths, [5, 4, 6]);
    let episode = &dataset.episodes[2];
    assert_eq!(episode.task, "Lift");
    let frame = &episode.frames[3];
    assert_eq!(frame.state[..3], [2.0, 3.0, 0.5]);
    assert_eq!(frame.timestamp, 3.0 / 20.0);
    for (side, image) in frame.images.iter().enumerate() {
        // Upright: row r holds red 4r; blue codes (demo index, frame, side).
        let pixel = |r: usize, c: usize| &image.rgb[(r * image.width + c) * 3..(r * image.width + c) * 3 + 3];
        assert_eq!(pixel(0, 0), [0, 0, (10 * 2 + 3 * 3 + side) as u8]);
        assert_eq!(pixel(15, 5), [60, 20, (10 * 2 + 3 * 3 + side) as u8]);
    }
}

#[test]
fn bad_robomimic_files_are_refused_naming_file_demo_and_key() {
    let e = Dataset::open(&fixture("robomimic-stereo.hdf5"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("name no stereo pairs") && e.contains("agentview_left_image"),
        "{e}"
    );

    let mut wrong = StereoMapping::default();
    wrong
        .add_flag("left=frontview_left,right=frontview_right")
        .unwrap();
    let e = Dataset::open_mapped(&fixture("robomimic-stereo.hdf5"), &wrong)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("data/demo_0/obs/frontview_left") && e.contains("no such observation"),
        "{e}"
    );

    let e = Dataset::open_mapped(&fixture("robomimic-nan.hdf5"), &mapping())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("robomimic-nan.hdf5")
            && e.contains("data/demo_1/actions")
            && e.contains("row 2, dimension 3 is NaN"),
        "{e}"
    );

    let e = Dataset::open_mapped(&fixture("robomimic-no-eef.hdf5"), &mapping())
        .unwrap_err()
        .to_string();
    assert!(e.contains("data/demo_1/obs/robot0_eef_pos"), "{e}");

    let e = Dataset::open(&fixture("no-such-file.hdf5"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no-such-file.hdf5"), "{e}");
    let not_hdf5 = std::env::temp_dir().join(format!("sp-not-hdf5-{}.hdf5", std::process::id()));
    std::fs::write(&not_hdf5, b"not an hdf5 file").unwrap();
    let e = Dataset::open(&not_hdf5).unwrap_err().to_string();
    std::fs::remove_file(&not_hdf5).ok();
    assert!(e.contains("not a readable HDF5 file"), "{e}");
}
