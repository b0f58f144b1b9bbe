//! `collect --aloha`: gym-aloha's scripted demonstrations written with LeRobot's aloha keys and
//! the stereo pair on `top`, which `train` reads like any stereo dataset and `eval --aloha`
//! runs closed loop.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::process::Command;

#[test]
fn an_aloha_dataset_records_with_lerobots_keys_and_trains() {
    let dir = std::env::temp_dir().join(format!("sp-aloha-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    let collect = Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args([
            "collect",
            "--aloha",
            "transfer-cube",
            "--episodes",
            "1",
            "--workers",
            "1",
        ])
        .args(["--image-size", "48", "64", "--out"])
        .arg(&data)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&collect.stdout);
    assert!(
        collect.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&collect.stderr)
    );
    assert!(
        stdout.contains("1 episodes, 400 frames of task aloha-transfer-cube"),
        "{stdout}"
    );
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["fps"], 50);
    assert_eq!(info["robot_type"], "aloha");
    let features = &info["features"];
    for key in [
        "observation.images.top",
        "observation.images.top_left",
        "observation.images.top_right",
    ] {
        assert!(features.get(key).is_some(), "{key} missing");
    }
    assert_eq!(features["observation.state"]["shape"][0], 14);
    assert_eq!(features["action"]["names"][13], "right_gripper");
    let stereo = &features["observation.images.top_left"]["info"]["stereo"];
    assert_eq!(stereo["baseline_m"], 0.08);
    assert_eq!(stereo["pair"], "observation.images.top_right");

    let train = Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args(["train", "--steps", "2", "--batch-size", "2", "--dataset"])
        .arg(&data)
        .arg("--out")
        .arg(dir.join("run"))
        .output()
        .unwrap();
    assert!(
        train.status.success(),
        "{}",
        String::from_utf8_lossy(&train.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// An expert that rarely succeeds is refused after a bounded number of seeds, naming its rate,
/// and leaves no dataset (insertion's scripted expert does not insert yet).
#[test]
fn a_failing_expert_is_refused_instead_of_searched_forever() {
    let dir = std::env::temp_dir().join(format!("sp-aloha-insertion-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let collect = Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args([
            "collect",
            "--aloha",
            "insertion",
            "--episodes",
            "1",
            "--image-size",
            "48",
            "64",
            "--out",
        ])
        .arg(dir.join("data"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&collect.stderr);
    assert!(!collect.status.success());
    assert!(err.contains("the expert succeeded on 0 of 30 seeds"), "{err}");
    assert!(!dir.join("data").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
