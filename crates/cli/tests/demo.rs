//! The main job end to end, shortened: `stereopolicy demo --quick` collects, trains both
//! methods, evaluates them and the expert, prints the table and writes the report.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::process::Command;

mod common;
use common::collected;

#[test]
fn quick_demo_writes_a_report_with_every_method() {
    let out = std::env::temp_dir().join(format!("sp-demo-quick-{}", std::process::id()));
    let run = Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args(["demo", "--quick", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    for method in ["expert", "StereoPolicy-DP", "RGB-DP"] {
        assert!(
            stdout.contains(&format!("| reach | 8 | {method}")),
            "{method} missing from\n{stdout}"
        );
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("StereoPolicy-DP") && report.contains("success.png"));
    assert!(
        report.contains("offset 500000, the report seeds, which no recipe was chosen on"),
        "{report}"
    );
    for file in [
        "success.png",
        "loss.png",
        "data/meta/info.json",
        "stereo/checkpoint/policy.json",
        "rgb/eval/results.json",
        "rgb/eval/rollouts.png",
        "stereo/eval/aim.json",
    ] {
        assert!(out.join(file).exists(), "{file}");
    }
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("stereo/eval/results.json")).unwrap())
            .unwrap();
    assert_eq!(results["episodes"].as_array().unwrap().len(), 3);
    // Where each policy's first chunk aims on `reach`, one row per held-out seed, finite.
    let aim: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("rgb/eval/aim.json")).unwrap()).unwrap();
    let aim = aim.as_array().unwrap();
    assert_eq!(aim.len(), 3);
    assert!(aim.iter().all(|e| {
        let m = &e["metrics"];
        m["depth"].as_f64().unwrap().is_finite() && m["lateral"].as_f64().unwrap() >= 0.0
    }));
    assert!(report.contains("First-chunk aim"));
    // The run is reproducible from its folder: the demo's recipe and each method's.
    let recipe = std::fs::read_to_string(out.join("recipe.toml")).unwrap();
    assert!(
        recipe.contains("episodes = 8") && recipe.contains("dataset_sha256"),
        "{recipe}"
    );
    let method = std::fs::read_to_string(out.join("stereo/recipe.toml")).unwrap();
    assert!(
        method.contains("variant = \"stereo\"") && method.contains("steps = 10"),
        "{method}"
    );

    // Stopped before RGB-DP began: `--resume` reuses the dataset and the finished stereo run,
    // trains RGB-DP, and gets the uninterrupted run's numbers.
    std::fs::remove_dir_all(out.join("rgb")).unwrap();
    let resume = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
            .args(["demo", "--quick", "--resume"])
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let resumed = resume(&[]);
    let again = String::from_utf8_lossy(&resumed.stdout);
    assert!(
        resumed.status.success(),
        "{again}\n{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    assert!(again.contains("demo: reusing"), "{again}");
    // method, success, stderr, first chunk, aim: everything but the train time
    let numbers = |table: &str, method: &str| -> Vec<String> {
        let row = table
            .lines()
            .find(|l| l.starts_with(&format!("| reach | 8 | {method} ")))
            .unwrap_or_else(|| panic!("no {method} row in\n{table}"));
        row.split('|').skip(3).take(5).map(str::to_string).collect()
    };
    for method in ["StereoPolicy-DP", "RGB-DP"] {
        assert_eq!(numbers(&stdout, method), numbers(&again, method), "{method}");
    }
    assert!(again.contains("from step 10 (resumed)"), "{again}");
    let other = resume(&["--eval-seed", "9"]);
    let stderr = String::from_utf8_lossy(&other.stderr);
    assert!(!other.status.success());
    assert!(
        stderr.contains("--resume") && stderr.contains("`eval_seed`"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn training_on_a_dataset_without_the_camera_names_it() {
    let dir = collected("missing", 2);
    // Drop the right camera from info.json: the stereo policy must refuse before training.
    let info = dir.join("data/meta/info.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&info).unwrap()).unwrap();
    v["features"]
        .as_object_mut()
        .unwrap()
        .remove("observation.images.front_right");
    std::fs::write(&info, v.to_string()).unwrap();
    let train = Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args(["train", "--steps", "1", "--dataset"])
        .arg(dir.join("data"))
        .arg("--out")
        .arg(dir.join("run"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&train.stderr);
    assert!(!train.status.success());
    assert!(err.contains("right"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn training_evaluates_on_the_benchmark_every_n_steps_and_refuses_another_task() {
    let dir = collected("periodic", 3);
    let train = |out: &str, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
            .args(["train", "--variant", "rgb", "--steps", "4", "--batch-size", "4"])
            .args(["--eval-every", "2", "--eval-episodes", "1", "--dataset"])
            .arg(dir.join("data"))
            .arg("--out")
            .arg(dir.join(out))
            .args(extra)
            .output()
            .unwrap()
    };
    let run = train("run", &[]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let rows: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("run/evals.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let steps: Vec<u64> = rows.iter().map(|r| r["step"].as_u64().unwrap()).collect();
    assert_eq!(steps, [2, 4]);
    assert!(
        rows.iter()
            .all(|r| r["episodes"] == 1 && r["success_rate"].as_f64().unwrap() <= 1.0)
    );
    assert!(dir.join("run/evals.png").exists());

    let wrong = train("wrong", &["--task", "pick-place"]);
    let err = String::from_utf8_lossy(&wrong.stderr);
    assert!(!wrong.status.success());
    assert!(
        err.contains("recorded on task") && err.contains("--task pick-place"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// With a frozen ViT from a file and augmentation off, a run keeps the ViT's features beside the
/// dataset (a hidden folder, outside the dataset's fingerprint) and the next run on the same
/// data and weights starts with them; a damaged file is reported and rebuilt, never fatal.
#[test]
fn a_frozen_vits_features_are_kept_beside_the_dataset_for_the_next_run() {
    let dir = collected("feature-cache", 1);
    let weights = dir.join("dinov2-small.safetensors");
    let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../vision/tests/fixtures/backbones.safetensors");
    sp_testing::write_hashed_state_dict(&weights, &sp_testing::metadata_json(fixture, "weights.dinov2-hf"));
    // the whole image, no random crops: the frozen features repeat from epoch to epoch
    let recipe = dir.join("whole-image.toml");
    std::fs::write(&recipe, "[policy.encoder.images]\ncrop_size = [64, 64]\n").unwrap();
    let train = |run: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
            .args(["train", "--steps", "1", "--batch-size", "1", "--workers", "1"])
            .args(["--backbone", "dinov2-vits14", "--backbone-weights"])
            .arg(&weights)
            .arg("--config")
            .arg(&recipe)
            .arg("--dataset")
            .arg(dir.join("data"))
            .arg("--out")
            .arg(dir.join(run))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(out.status.success(), "{err}");
        err
    };
    let first = train("first");
    assert!(first.contains("images kept"), "{first}");
    let folder = dir.join("data/.stereopolicy-features");
    let files: Vec<_> = std::fs::read_dir(&folder)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let name = files[0].file_name().unwrap().to_string_lossy().to_string();
    assert!(
        name.starts_with("view0-dino-") && name.ends_with(".features"),
        "{name}"
    );
    let second = train("second");
    assert!(second.contains("features from an earlier run"), "{second}");
    let first_recipe = std::fs::read_to_string(dir.join("first/recipe.toml")).unwrap();
    let second_recipe = std::fs::read_to_string(dir.join("second/recipe.toml")).unwrap();
    let sha = |r: &str| {
        r.lines()
            .find(|l| l.starts_with("dataset_sha256"))
            .map(str::to_string)
    };
    assert!(sha(&first_recipe).is_some(), "{first_recipe}");
    assert_eq!(
        sha(&first_recipe),
        sha(&second_recipe),
        "the cache is not part of the data"
    );

    std::fs::write(&files[0], b"damaged, not a cache").unwrap();
    let third = train("third");
    assert!(
        third.contains("warning") && third.contains("not a feature cache") && third.contains("images kept"),
        "{third}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
