//! An imported LeRobot DiffusionPolicy computes what LeRobot's own code computes: the global
//! condition, the UNet output and the action chunk of the same observation and noise, within
//! 1e-4. Fixtures: tools/golden/make_lerobot_diffusion_fixtures.py (LeRobot 0.4.4), one with
//! LeRobot's defaults (shared encoder, GroupNorm, FiLM scale, DDPM-100, ImageNet pixel
//! statistics, a constant action dimension) and one variant (an encoder per camera, frozen
//! BatchNorm, FiLM without scale, DDIM-10, min-max pixels, mean-std state).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::HashMap;
use std::path::Path;

use burn::prelude::*;
use common::{check, checkpoint, expected, fixture_metadata, given_noise, observation, refusal};
use sp_import::{Imported, import_lerobot};
use sp_policy::DiffusionPolicy;
use sp_testing::{Array, serialize_f32, values};

/// LeRobot's condition columns in our order: per step [cameras, state] from [state, cameras].
fn in_our_order(lerobot: &Array, steps: usize, state_dim: usize) -> Vec<f32> {
    let values = lerobot.f32();
    let width = lerobot.shape[1] / steps;
    let features = width - state_dim;
    values
        .chunks_exact(lerobot.shape[1])
        .flat_map(|row| {
            (0..steps).flat_map(move |s| {
                let step = &row[s * width..(s + 1) * width];
                step[state_dim..state_dim + features]
                    .iter()
                    .chain(&step[..state_dim])
                    .copied()
                    .collect::<Vec<_>>()
            })
        })
        .collect()
}

fn parity(name: &str) {
    let device = Device::flex();
    let dir = checkpoint(name, "parity", |_| {});
    let Imported { policy, cameras, .. } = import_lerobot(&dir, &device).unwrap();
    let expected = expected(name);
    let fixture_cameras: Vec<String> = serde_json::from_str(&fixture_metadata(name, "cameras")).unwrap();
    assert_eq!(cameras, fixture_cameras, "camera order is LeRobot's");
    let obs = observation(&expected, &device);
    let config = policy.config().clone();

    let cond = policy.global_condition(&obs).unwrap();
    let lerobot_cond = in_our_order(&expected["global_cond"], config.obs_steps, config.state_dim);
    check(
        "LeRobot",
        &format!("{name}: global condition"),
        &values(cond.clone()),
        &lerobot_cond,
    );

    let noise = given_noise(&expected, &device);
    let t: f32 = fixture_metadata(name, "first_timestep").parse().unwrap();
    let b = obs.batch_size();
    let output = policy
        .unet
        .forward(noise.initial.clone(), Tensor::full([b], t, &device), cond);
    check(
        "LeRobot",
        &format!("{name}: UNet output at t = {t}"),
        &values(output),
        &expected["first_unet_output"].f32(),
    );

    let chunk = values(policy.sample_with_noise(&obs, &noise).unwrap());
    check(
        "LeRobot",
        &format!("{name}: action chunk"),
        &chunk,
        &expected["actions"].f32(),
    );

    // Saved in our format and loaded back, it samples the same chunk.
    let saved = dir.join("ours");
    policy.save(&saved).unwrap();
    let reloaded = DiffusionPolicy::load(&saved, &device).unwrap();
    assert_eq!(reloaded.config(), &config);
    assert_eq!(values(reloaded.sample_with_noise(&obs, &noise).unwrap()), chunk);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn lerobot_defaults_match_lerobot() {
    parity("default");
}

#[test]
fn lerobot_variant_matches_lerobot() {
    parity("variant");
}

#[test]
fn what_cannot_be_run_the_same_way_is_refused_by_name() {
    type Edit = Box<dyn FnOnce(&mut serde_json::Value)>;
    let cases: Vec<(&str, Edit, &str)> = vec![
        ("type", Box::new(|c| c["type"] = "act".into()), "`type`"),
        (
            "backbone",
            Box::new(|c| c["vision_backbone"] = "resnet34".into()),
            "vision_backbone",
        ),
        (
            "resize",
            Box::new(|c| c["resize_shape"] = serde_json::json!([96, 96])),
            "resize_shape",
        ),
        (
            "crop",
            Box::new(|c| c["crop_shape"] = serde_json::json!([81, 81])),
            "round half to even",
        ),
        (
            "env",
            Box::new(|c| {
                c["input_features"]["observation.environment_state"] =
                    serde_json::json!({"type": "ENV", "shape": [4]})
            }),
            "observation.environment_state",
        ),
        (
            "beta",
            Box::new(|c| c["beta_schedule"] = "sigmoid".into()),
            "beta_schedule",
        ),
        (
            "field",
            Box::new(|c| c.as_object_mut().unwrap().remove("down_dims").map(drop).unwrap()),
            "down_dims",
        ),
    ];
    for (tag, edit, expected) in cases {
        let err = refusal(&checkpoint("default", tag, edit), import_lerobot);
        assert!(
            err.contains("config.json") && err.contains(expected),
            "{tag}: {err}"
        );
    }
}

#[test]
fn broken_files_are_refused_by_name() {
    let dir = checkpoint("default", "no-stats", |_| {});
    std::fs::remove_file(dir.join("policy_preprocessor_step_3_normalizer_processor.safetensors")).unwrap();
    let err = refusal(&dir, import_lerobot);
    assert!(
        err.contains("policy_preprocessor_step_3_normalizer_processor.safetensors"),
        "{err}"
    );

    // MIN_MAX state whose statistics file has only its mean and std: LeRobot refuses to run it.
    let dir = checkpoint("default", "no-min-max", |_| {});
    let stats = dir.join("policy_preprocessor_step_3_normalizer_processor.safetensors");
    let mut file = sp_testing::load(stats.clone());
    file.retain(|k, _| k != "observation.state.min" && k != "observation.state.max");
    let dict: Vec<_> = file
        .into_iter()
        .map(|(k, a)| (k, a.shape.clone(), a.f32()))
        .collect();
    std::fs::write(&stats, serialize_f32(&dict)).unwrap();
    let err = refusal(&dir, import_lerobot);
    assert!(
        err.contains("observation.state.min") && err.contains("MIN_MAX"),
        "{err}"
    );

    let dir = checkpoint("default", "truncated", |_| {});
    let model = dir.join("model.safetensors");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&model, &bytes[..bytes.len() / 2]).unwrap();
    let err = refusal(&dir, import_lerobot);
    assert!(
        err.contains("model.safetensors") && err.contains("not a safetensors file"),
        "{err}"
    );

    // The legacy in-model statistics of LeRobot before 0.4, and a weight missing.
    let dir = checkpoint("default", "legacy", |_| {});
    edit_model(&dir, |file| {
        file.insert(
            "normalize_inputs.buffer_observation_state.min".into(),
            Array {
                shape: vec![3],
                values: vec![0.0; 3],
            },
        );
    });
    let err = refusal(&dir, import_lerobot);
    assert!(err.contains("migrate_policy_normalization"), "{err}");

    let dir = checkpoint("default", "missing-key", |_| {});
    edit_model(&dir, |file| {
        file.remove("diffusion.unet.final_conv.1.bias").unwrap();
    });
    let err = refusal(&dir, import_lerobot);
    assert!(
        err.contains("model.safetensors") && err.contains("final_conv.bias"),
        "{err}"
    );
}

/// Rewrites `dir/model.safetensors` after `edit` changed its tensors.
fn edit_model(dir: &Path, edit: impl FnOnce(&mut HashMap<String, Array>)) {
    let model = dir.join("model.safetensors");
    let mut file = sp_testing::load(model.clone());
    edit(&mut file);
    let dict: Vec<_> = file
        .into_iter()
        .map(|(k, a)| (k, a.shape.clone(), a.f32()))
        .collect();
    std::fs::write(&model, serialize_f32(&dict)).unwrap();
}
