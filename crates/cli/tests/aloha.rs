//! `collect --aloha`: gym-aloha's scripted demonstrations written with LeRobot's aloha keys and
//! the stereo pair on `top`, which `train` reads like any stereo dataset and `eval --aloha`
//! runs closed loop.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

mod common;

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

    common::trained("stereo", &data, &dir.join("run"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `collect --aloha --wrist`: a pair on each gripper beside the one on `top`, calibrated
/// without a pose in the world (they move); a stereo policy trains on all three pairs and an RGB
/// policy on LeRobot's cameras (`top` itself and each wrist pair's left image, named by a
/// one-camera mapping), and `eval --aloha` renders for each what it was trained on.
#[test]
fn wrist_pairs_record_and_both_camera_sets_train_and_run_closed_loop() {
    let dir = std::env::temp_dir().join(format!("sp-aloha-wrist-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.join("data");
    let stereopolicy = || Command::new(env!("CARGO_BIN_EXE_stereopolicy"));
    let succeed = |command: &mut Command| {
        let run = command.output().unwrap();
        assert!(
            run.status.success(),
            "{}\n{}",
            String::from_utf8_lossy(&run.stdout),
            String::from_utf8_lossy(&run.stderr)
        );
    };
    succeed(
        stereopolicy()
            .args(["collect", "--aloha", "insertion", "--wrist", "--episodes", "1"])
            .args(["--workers", "1", "--image-size", "48", "64", "--out"])
            .arg(&data),
    );
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("meta/info.json")).unwrap()).unwrap();
    let features = &info["features"];
    for view in ["left_wrist", "right_wrist"] {
        let stereo = &features[format!("observation.images.{view}_left")]["info"]["stereo"];
        assert_eq!(
            stereo["baseline_m"].as_f64().map(|b| (b * 1e6).round()),
            Some(30000.0)
        );
        assert!(
            stereo.get("world_from_camera").is_none_or(|p| p.is_null()),
            "{stereo}"
        );
        assert!(features.get(format!("observation.images.{view}_right")).is_some());
    }
    let lerobot = "--stereo=view=top,left=observation.images.top";
    let wrist_lefts = [
        "--stereo=view=left_wrist,left=observation.images.left_wrist_left",
        "--stereo=view=right_wrist,left=observation.images.right_wrist_left",
    ];
    for (name, extra) in [
        ("stereo", vec![]),
        (
            "rgb",
            [vec!["--variant", "rgb", lerobot], wrist_lefts.to_vec()].concat(),
        ),
    ] {
        let run = dir.join(name);
        succeed(
            stereopolicy()
                .args(["train", "--steps", "2", "--batch-size", "2", "--dataset"])
                .arg(&data)
                .args(&extra)
                .arg("--out")
                .arg(&run),
        );
        succeed(
            stereopolicy()
                .args(["eval", "--aloha", "insertion", "--episodes", "1", "--checkpoint"])
                .arg(run.join("checkpoint"))
                .arg("--out")
                .arg(run.join("eval")),
        );
        assert!(run.join("eval/results.json").exists());
    }
    // Served, the RGB policy's server says which cameras its views were trained on, and the
    // evaluation renders those (`top` itself): the rollout equals the local one frame for frame.
    let rgb = dir.join("rgb");
    let mut server = stereopolicy()
        .args(["serve", "--port", "0", "--checkpoint"])
        .arg(rgb.join("checkpoint"))
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The reader lives until the server is killed: closing the pipe early would fail the
    // server's next line ("request keys: ...").
    let mut server_stdout = std::io::BufReader::new(server.stdout.take().unwrap());
    let mut banner = String::new();
    std::io::BufRead::read_line(&mut server_stdout, &mut banner).unwrap();
    let url = banner
        .split_whitespace()
        .find(|w| w.starts_with("ws://"))
        .unwrap_or_else(|| panic!("no address in {banner:?}"))
        .to_string();
    let served = stereopolicy()
        .args([
            "eval",
            "--aloha",
            "insertion",
            "--episodes",
            "1",
            "--server",
            &url,
            "--out",
        ])
        .arg(rgb.join("served"))
        .output()
        .unwrap();
    let _ = server.kill();
    let _ = server.wait();
    drop(server_stdout);
    assert!(
        served.status.success(),
        "{}",
        String::from_utf8_lossy(&served.stderr)
    );
    let episodes = |eval: &str| {
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(rgb.join(eval).join("results.json")).unwrap())
                .unwrap();
        json["episodes"].clone()
    };
    assert_eq!(episodes("eval"), episodes("served"));
    assert!(
        std::fs::read(rgb.join("eval/rollouts.png")).unwrap()
            == std::fs::read(rgb.join("served/rollouts.png")).unwrap(),
        "the served rollout's frames differ from the local one's"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `demo --aloha insertion`, shortened: gym-aloha's scripted expert records, both policies
/// train and run closed loop on the same seeds as the expert, with the task's reward stages.
#[test]
fn a_quick_aloha_demo_compares_both_policies_with_the_expert() {
    let out = std::env::temp_dir().join(format!("sp-aloha-demo-{}", std::process::id()));
    let run = Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args([
            "demo",
            "--quick",
            "--aloha",
            "insertion",
            "--image-size",
            "48",
            "64",
            "--eval-seed",
            "5000",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        stdout.contains("| aloha-insertion | 2 | expert (scripted, privileged state) | 100.0%"),
        "{stdout}"
    );
    for method in ["StereoPolicy-DP", "RGB-DP"] {
        assert!(
            stdout.contains(&format!("| aloha-insertion | 2 | {method}")),
            "{stdout}"
        );
    }
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stereo/eval/results.json")).unwrap())
            .unwrap();
    assert_eq!(results["episodes"].as_array().unwrap().len(), 2);
    assert_eq!(results["stages"][3], "inserted");
    let recipe = std::fs::read_to_string(out.join("recipe.toml")).unwrap();
    assert!(recipe.contains("aloha = \"insertion\""), "{recipe}");
    // RGB-DP reads gym-aloha's `top` itself (LeRobot's default), recorded beside its checkpoint
    // for `eval`; the stereo policy reads the dataset's own pair.
    let rgb = std::fs::read_to_string(out.join("rgb/recipe.toml")).unwrap();
    assert!(
        rgb.contains("[stereo.top]") && rgb.contains("left = \"observation.images.top\""),
        "{rgb}"
    );
    assert!(out.join("rgb/checkpoint/stereo_mapping.json").exists());
    assert!(!out.join("stereo/checkpoint/stereo_mapping.json").exists());
    // Off the report seeds the report says its figures are development figures.
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains("offset 5000, not the report or study seeds"),
        "{report}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// `study modalities --aloha`, shortened: depth methods train on an ALOHA dataset recorded with
/// the pair's left depth, and are evaluated in gym-aloha's scene with depth; their clouds are
/// cropped to ALOHA's table. `no-wrist` runs with and without the grippers' pairs; a study that
/// moves the benchmark's cameras is refused by name.
#[test]
fn an_aloha_study_runs_the_depth_methods_and_refuses_to_move_the_cameras() {
    let out = std::env::temp_dir().join(format!("sp-aloha-study-{}", std::process::id()));
    let study = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
            .arg("study")
            .args(args)
            .args(["--aloha", "insertion", "--image-size", "48", "64"])
            .args(["--demos", "1", "--steps", "2", "--eval-episodes", "1", "--out"])
            .arg(out.join(args[0]))
            .output()
            .unwrap()
    };
    let angles = study(&["camera-angles"]);
    let stderr = String::from_utf8_lossy(&angles.stderr);
    assert!(!angles.status.success());
    assert!(
        stderr.contains("study camera-angles moves the benchmark's cameras"),
        "{stderr}"
    );
    // no-wrist runs: with the grippers' pairs (three views) and without
    let wrist = study(&["no-wrist", "--methods", "stereo"]);
    assert!(
        wrist.status.success(),
        "{}",
        String::from_utf8_lossy(&wrist.stderr)
    );
    let report = std::fs::read_to_string(out.join("no-wrist/report.md")).unwrap();
    assert!(
        report.contains("with wrist") && report.contains("no wrist"),
        "{report}"
    );

    let run = study(&["modalities", "--methods", "rgbd,pcd-dp3"]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("modalities/data/meta/info.json")).unwrap())
            .unwrap();
    assert!(info["features"].get("observation.depth.top_left").is_some());
    for method in ["rgbd", "pcd-dp3"] {
        let run = out.join(format!("modalities/runs/{method}/seed-0"));
        let results: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("eval/results.json")).unwrap()).unwrap();
        assert_eq!(results["stages"][3], "inserted", "{method}");
        if method == "pcd-dp3" {
            let recipe = std::fs::read_to_string(run.join("recipe.toml")).unwrap();
            assert!(recipe.contains("min = [\n    -0.5,\n    0.1,"), "{recipe}");
        }
    }
    let report = std::fs::read_to_string(out.join("modalities/report.md")).unwrap();
    assert!(
        report.contains("study modalities --aloha insertion --budget quick --methods rgbd,pcd-dp3 --demos 1")
            && report.contains("--image-size 48 64"),
        "{report}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
