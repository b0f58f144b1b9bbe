//! `stereopolicy inspect` prints the reference numbers (the acceptance commands).
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::process::Command;

use serde_json::Value;

/// `stereopolicy inspect <args>`.
fn run_inspect(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_stereopolicy"))
        .arg("inspect")
        .args(args)
        .output()
        .unwrap()
}

fn inspect(args: &[&str]) -> Value {
    let out = run_inspect(args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn unet_paper_preset_has_the_reference_parameter_count() {
    // 255,612,042: the original diffusion_policy ConditionalUnet1D with down_dims [512, 1024, 2048],
    // kernel 5, 8 groups, step embedding 128, cond_predict_scale, input 10, global cond 274.
    let v = inspect(&[
        "unet",
        "--preset",
        "paper",
        "--action-dim",
        "10",
        "--cond-dim",
        "274",
    ]);
    assert_eq!(v["params"]["total"], 255_612_042);
    let parts: u64 = [
        "diffusion_step_encoder",
        "down_modules",
        "mid_modules",
        "up_modules",
        "final_conv",
    ]
    .iter()
    .map(|k| v["params"][k].as_u64().unwrap())
    .sum();
    assert_eq!(parts, 255_612_042);
}

#[test]
fn ddim_8_timesteps_and_betas() {
    let v = inspect(&["scheduler", "--kind", "ddim", "--inference-steps", "8"]);
    let t: Vec<u64> = v["timesteps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect();
    assert_eq!(t, [84, 72, 60, 48, 36, 24, 12, 0]);
    let betas = v["betas"].as_array().unwrap();
    assert!((betas[0].as_f64().unwrap() - 6.3128e-4).abs() < 1e-7);
    assert!((betas[99].as_f64().unwrap() - 0.999).abs() < 1e-6);
}

#[test]
fn impossible_configuration_is_refused_with_the_field() {
    let out = run_inspect(&[
        "unet",
        "--preset",
        "paper",
        "--action-dim",
        "10",
        "--cond-dim",
        "4",
        "--horizon",
        "10",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("horizon"), "{err}");
    let out = run_inspect(&["scheduler", "--kind", "ddim", "--inference-steps", "0"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("inference_steps"));
}

mod common;

/// `inspect dataset`: a collected dataset's counts and stereo pairs from its metadata, and with
/// `--sheet` a PNG of its episodes.
#[test]
fn a_dataset_is_described_and_drawn() {
    let dir = common::collected("inspect-dataset", 2);
    let sheet = dir.join("sheet.png");
    let v = inspect(&[
        "dataset",
        dir.join("data").to_str().unwrap(),
        "--sheet",
        sheet.to_str().unwrap(),
        "--sheet-episodes",
        "2",
    ]);
    assert_eq!(v["episodes"], 2);
    assert!(!v["stereo_pairs"].as_array().unwrap().is_empty(), "{v}");
    let png = std::fs::read(&sheet).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // another camera by its key; a key the dataset lacks is named with the ones it has
    let data = dir.join("data");
    let with_camera = |key: &str| {
        run_inspect(&[
            "dataset",
            data.to_str().unwrap(),
            "--sheet",
            sheet.to_str().unwrap(),
            "--sheet-camera",
            key,
        ])
    };
    assert!(with_camera("observation.images.front_right").status.success());
    let missing = with_camera("observation.images.top");
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(
        !missing.status.success()
            && err.contains("no camera `observation.images.top`")
            && err.contains("front_left"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
