//! `study modalities`, shortened: the depth methods train and evaluate beside the image ones on
//! one dataset recorded with depth, a second invocation continues (finished runs are not
//! redone), and one with another recipe is refused.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::process::{Command, Output};

fn study(out: &std::path::Path, steps: &str) -> Output {
    Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args(["study", "modalities", "--methods", "rgbd,pcd-dp3", "--demos", "4"])
        .args([
            "--steps",
            steps,
            "--eval-episodes",
            "2",
            "--checkpoints",
            "2",
            "--out",
        ])
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn a_study_runs_continues_and_refuses_another_recipe() {
    let out = std::env::temp_dir().join(format!("sp-study-{}", std::process::id()));
    let first = study(&out, "4");
    let stdout = String::from_utf8_lossy(&first.stdout);
    assert!(
        first.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&first.stderr)
    );
    for method in ["RGBD-DP", "PCD-DP3"] {
        assert!(
            stdout.contains(&format!("| {method} | 1 |")),
            "{method} missing from\n{stdout}"
        );
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    let runs = json["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    // The step-2 checkpoint and the final one were evaluated.
    let steps: Vec<u64> = runs[1]["checkpoints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, [2, 4]);
    for file in [
        "report.md",
        "success.png",
        "study.toml",
        "runs/pcd-dp3/seed-0/eval/rollouts.png",
    ] {
        assert!(out.join(file).exists(), "{file} missing");
    }

    let again = study(&out, "4");
    let stdout = String::from_utf8_lossy(&again.stdout);
    assert!(again.status.success(), "{stdout}");
    assert_eq!(stdout.matches("done before, skipped").count(), 2, "{stdout}");
    // The continued study still pairs the runs' episodes (read back from each run's eval).
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    let paired = report
        .split("Seed by seed")
        .nth(1)
        .unwrap_or_else(|| panic!("{report}"));
    assert!(
        paired
            .lines()
            .any(|l| l.starts_with("| PCD-DP3") && l.contains("| RGBD-DP") && l.contains(" | 1 | ")),
        "{paired}"
    );

    let other = study(&out, "6");
    let stderr = String::from_utf8_lossy(&other.stderr);
    assert!(!other.status.success());
    assert!(
        stderr.contains("training.steps") && stderr.contains("another --out"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_design_study_records_a_dataset_per_scene_and_applies_its_overrides() {
    let out = std::env::temp_dir().join(format!("sp-study-design-{}", std::process::id()));
    let run_with = |study: &str, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
            .args([
                "study",
                study,
                "--demos",
                "3",
                "--steps",
                "2",
                "--eval-episodes",
                "1",
                "--out",
            ])
            .arg(out.join(study))
            .args(extra)
            .output()
            .unwrap()
    };
    let run = |study: &str| run_with(study, &[]);
    let wrist = run("no-wrist");
    let stdout = String::from_utf8_lossy(&wrist.stdout);
    assert!(
        wrist.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&wrist.stderr)
    );
    for row in ["| with wrist | StereoPolicy-DP |", "| no wrist | RGB-DP |"] {
        assert!(stdout.contains(row), "{row} missing from\n{stdout}");
    }
    // The study's own scene has no wrist camera: the wrist runs record their own dataset.
    let datasets: Vec<String> = std::fs::read_dir(out.join("no-wrist/datasets"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let baseline = sp_sim::RigConfig::default().baseline_m;
    assert_eq!(
        datasets,
        [format!("reach-frontview-b{baseline:.3}-d0.80-wrist-64x64-3demos")]
    );

    let components = run("components");
    assert!(
        components.status.success(),
        "{}",
        String::from_utf8_lossy(&components.stderr)
    );
    let recipe =
        std::fs::read_to_string(out.join("components/runs/mean-readout/stereo/seed-0/recipe.toml")).unwrap();
    assert!(recipe.contains("readout = \"mean\""), "{recipe}");

    // The grid is part of the command a report gives to reproduce it.
    let grid = run_with(
        "baseline-distance",
        &["--baselines", "0.05", "--distances", "0.7"],
    );
    assert!(grid.status.success(), "{}", String::from_utf8_lossy(&grid.stderr));
    let report = std::fs::read_to_string(out.join("baseline-distance/report.md")).unwrap();
    assert!(report.contains("--baselines 0.05 --distances 0.7"), "{report}");
    assert!(out.join("baseline-distance/success_vs_r.png").exists());
    std::fs::remove_dir_all(&out).unwrap();
}

/// `study backbones` runs the networks whose files are present beside the from-scratch default,
/// names the missing ones as skipped, and each pretrained run's recipe records its file.
#[test]
fn the_backbone_study_runs_the_files_it_has_and_names_the_ones_it_lacks() {
    let out = std::env::temp_dir().join(format!("sp-study-backbones-{}", std::process::id()));
    let weights = out.join("weights");
    std::fs::create_dir_all(&weights).unwrap();
    let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../vision/tests/fixtures/backbones.safetensors");
    sp_testing::write_hashed_state_dict(
        &weights.join("resnet18.safetensors"),
        &sp_testing::metadata_json(fixture, "weights.resnet18"),
    );
    let study = Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .args([
            "study",
            "backbones",
            "--demos",
            "3",
            "--steps",
            "2",
            "--eval-episodes",
            "1",
        ])
        .arg("--weights-dir")
        .arg(&weights)
        .arg("--out")
        .arg(out.join("study"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&study.stdout);
    assert!(
        study.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&study.stderr)
    );
    for text in [
        "| ResNet18-GN from scratch + FPN (the default) | StereoPolicy-DP |",
        "| ResNet18 ImageNet (torchvision) + FPN | StereoPolicy-DP |",
        "skipped, no weights file: `dinov2-vits14`",
        "skipped, no weights file: `siglip-so400m14`",
    ] {
        assert!(stdout.contains(text), "{text} missing from\n{stdout}");
    }
    let report = std::fs::read_to_string(out.join("study/report.md")).unwrap();
    assert!(
        report.contains("**Skipped, no weights file:** `edgenext-small`")
            && report.contains("`dinov2-vits14` ("),
        "{report}"
    );
    assert!(report.contains("--weights-dir"), "{report}");
    let recipe = std::fs::read_to_string(out.join("study/runs/resnet18/stereo/seed-0/recipe.toml")).unwrap();
    assert!(
        recipe.contains("sha256") && recipe.contains("resnet18.safetensors"),
        "{recipe}"
    );
    std::fs::remove_dir_all(&out).unwrap();
}
