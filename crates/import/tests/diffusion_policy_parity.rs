//! An imported Diffusion Policy checkpoint computes what DP's code computes: the global
//! condition, the UNet output and the action chunk of the same observation and noise, within
//! 1e-4. Fixtures: tools/golden/make_diffusion_policy_fixtures.py (robomimic 0.2.0's encoder,
//! DP's ConditionalUnet1D, diffusers' schedulers, DP's glue), exported by
//! tools/export_diffusion_policy.py from a `.ckpt` saved as DP saves one: `lift` (two cameras
//! then three low-dim keys, GroupNorm, FiLM with scale, DDPM-100, DP's image range normaliser)
//! and `pusht` (the state first, BatchNorm on running statistics, FiLM bias only, DDIM-10, a
//! per-channel image normaliser).
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::HashMap;
use std::path::PathBuf;

use burn::prelude::*;
use common::{check, given_noise, observation, refusal};
use safetensors::{Dtype, SafeTensors};
use sp_import::{Imported, import_policy};
use sp_testing::{Array, fixture_path, metadata_json, values, write_hashed_export, write_tensors};

fn fixture(name: &str) -> PathBuf {
    fixture_path(env!("CARGO_MANIFEST_DIR"), &format!("dp-{name}"))
}

fn metadata(name: &str, key: &str) -> String {
    metadata_json(fixture(name).join("expected.safetensors"), key)
}

/// The fixture's export made whole in a fresh folder: config.json (after `edit`) and
/// model.safetensors written back from the hashed names, their aliases and rest.safetensors,
/// with each tensor's dtype as DP saved it.
fn export(name: &str, tag: &str, edit: impl FnOnce(&mut serde_json::Value)) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sp-import-dp-{name}-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // Rewritten only when edited: serde_json sorts object keys, and shape_meta's order matters.
    let text = std::fs::read_to_string(fixture(name).join("config.json")).unwrap();
    let original: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut config = original.clone();
    edit(&mut config);
    let text = if config == original {
        text
    } else {
        serde_json::to_string_pretty(&config).unwrap()
    };
    std::fs::write(dir.join("config.json"), text).unwrap();

    let written = write_hashed_export(
        &dir.join("model.safetensors"),
        fixture(name).join("expected.safetensors"),
        fixture(name).join("rest.safetensors"),
    );
    let exported: usize = metadata(name, "exported_keys").parse().unwrap();
    assert_eq!(written, exported, "every tensor of DP's export is written back");
    dir
}

fn expected(name: &str) -> HashMap<String, Array> {
    sp_testing::load(fixture(name).join("expected.safetensors"))
}

/// DP's condition columns (per step, `condition`: the `shape_meta` keys and widths in DP's
/// order) in ours (the cameras, then the low-dim keys).
fn in_our_order(dp: &Array, condition: &[(String, usize)], imported: &Imported) -> Vec<f32> {
    let step_width: usize = condition.iter().map(|(_, w)| w).sum();
    let block = |key: &str| -> std::ops::Range<usize> {
        let start: usize = condition
            .iter()
            .take_while(|(k, _)| k != key)
            .map(|(_, w)| w)
            .sum();
        let (_, width) = condition.iter().find(|(k, _)| k == key).unwrap();
        start..start + width
    };
    let ours: Vec<std::ops::Range<usize>> = imported
        .cameras
        .iter()
        .map(String::as_str)
        .chain(imported.state_key.split(" + "))
        .map(block)
        .collect();
    dp.f32()
        .chunks_exact(step_width)
        .flat_map(|step| {
            ours.iter()
                .flat_map(|r| step[r.clone()].to_vec())
                .collect::<Vec<_>>()
        })
        .collect()
}

fn parity(name: &str) {
    let device = Device::flex();
    let dir = export(name, "parity", |_| {});
    let imported = import_policy(&dir, &device).unwrap();
    assert_eq!(imported.format, sp_import::diffusion_policy::FORMAT);
    let cameras: Vec<String> = serde_json::from_str(&metadata(name, "cameras")).unwrap();
    assert_eq!(imported.cameras, cameras, "camera order is shape_meta's");
    let states: Vec<String> = serde_json::from_str(&metadata(name, "state_keys")).unwrap();
    assert_eq!(imported.state_key, states.join(" + "));
    let expected = expected(name);
    let obs = observation(&expected, &device);
    let policy = &imported.policy;
    let condition: Vec<(String, usize)> = serde_json::from_str(&metadata(name, "condition")).unwrap();

    let cond = policy.global_condition(&obs).unwrap();
    check(
        "DP",
        &format!("{name}: global condition"),
        &values(cond.clone()),
        &in_our_order(&expected["global_cond"], &condition, &imported),
    );

    let noise = given_noise(&expected, &device);
    let t: f32 = metadata(name, "first_timestep").parse().unwrap();
    let b = obs.batch_size();
    let output = policy
        .unet
        .forward(noise.initial.clone(), Tensor::full([b], t, &device), cond);
    check(
        "DP",
        &format!("{name}: UNet output at t = {t}"),
        &values(output),
        &expected["first_unet_output"].f32(),
    );

    let chunk = policy.sample_with_noise(&obs, &noise).unwrap();
    check(
        "DP",
        &format!("{name}: action chunk (horizon)"),
        &values(chunk.clone()),
        &expected["action_pred"].f32(),
    );
    // The executed actions: DP's [To - 1, To - 1 + n_action_steps).
    let c = policy.config();
    let [b, _, a] = chunk.dims();
    let executed = chunk.slice([0..b, c.obs_steps - 1..c.obs_steps - 1 + c.action_steps, 0..a]);
    check(
        "DP",
        &format!("{name}: executed actions"),
        &values(executed),
        &expected["action"].f32(),
    );
    // As evaluation and serving run it: frozen BatchNorms (pusht's) folded into the convolutions.
    let folded = imported.policy.clone().fold_batch_norm();
    check(
        "DP",
        &format!("{name}: action chunk, BatchNorm folded"),
        &values(folded.sample_with_noise(&obs, &noise).unwrap()),
        &expected["action_pred"].f32(),
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_robomimic_lift_policy_matches_diffusion_policy() {
    parity("lift");
}

#[test]
fn a_state_first_batchnorm_ddim_policy_matches_diffusion_policy() {
    parity("pusht");
}

#[test]
fn what_cannot_be_run_the_same_way_is_refused_by_name() {
    type Edit = Box<dyn FnOnce(&mut serde_json::Value)>;
    let cases: Vec<(&str, Edit, &str)> = vec![
        (
            "class",
            Box::new(|c| {
                c["policy"]["_target_"] =
                    "diffusion_policy.policy.diffusion_transformer_hybrid_image_policy.DiffusionTransformerHybridImagePolicy".into()
            }),
            "policy._target_",
        ),
        (
            "inpainting",
            Box::new(|c| c["policy"]["obs_as_global_cond"] = false.into()),
            "policy.obs_as_global_cond",
        ),
        (
            "random-crop",
            Box::new(|c| c["policy"]["eval_fixed_crop"] = false.into()),
            "policy.eval_fixed_crop",
        ),
        (
            "crop-rounding",
            Box::new(|c| c["policy"]["crop_shape"] = serde_json::json!([81, 81])),
            "round half to even",
        ),
        (
            "scheduler",
            Box::new(|c| {
                c["policy"]["noise_scheduler"]["_target_"] =
                    "diffusers.schedulers.scheduling_dpmsolver_multistep.DPMSolverMultistepScheduler".into()
            }),
            "policy.noise_scheduler._target_",
        ),
        (
            "variance",
            Box::new(|c| c["policy"]["noise_scheduler"]["variance_type"] = "fixed_small_log".into()),
            "policy.noise_scheduler.variance_type",
        ),
        (
            "depth",
            Box::new(|c| {
                c["policy"]["shape_meta"]["obs"]["agentview_depth"] =
                    serde_json::json!({"shape": [1, 84, 84], "type": "depth"})
            }),
            "policy.shape_meta.obs.agentview_depth.type",
        ),
    ];
    for (tag, edit, expected) in cases {
        let err = refusal(&export("lift", tag, edit), import_policy);
        assert!(
            err.contains("config.json") && err.contains(expected),
            "{tag}: {err}"
        );
    }
}

#[test]
fn broken_state_dicts_are_refused_by_key() {
    // Each edit of the exported tensors, and what the error must name.
    type Edit = Box<dyn FnOnce(&mut Vec<(String, Dtype, Vec<usize>, Vec<u8>)>)>;
    let find = |t: &mut Vec<(String, Dtype, Vec<usize>, Vec<u8>)>, key: &str| -> usize {
        t.iter()
            .position(|(k, ..)| k == key)
            .unwrap_or_else(|| panic!("{key}"))
    };
    let copy = "obs_encoder.obs_nets.agentview_image.nets.0.nets.0.weight";
    let cases: Vec<(&str, Edit, &str)> = vec![
        (
            "normalizer",
            Box::new(move |t| {
                let i = find(t, "normalizer.params_dict.robot0_eef_quat.scale");
                t.remove(i);
            }),
            "normalizer.params_dict.robot0_eef_quat.scale",
        ),
        (
            "copy",
            Box::new(move |t| {
                let i = find(t, copy);
                t[i].3[0] ^= 0x40;
            }),
            copy,
        ),
        (
            "temperature",
            Box::new(move |t| {
                let i = find(t, "obs_encoder.obs_nets.agentview_image.pool.temperature");
                t[i].3 = 2.0f32.to_le_bytes().to_vec();
            }),
            "temperature",
        ),
        (
            "missing",
            Box::new(move |t| {
                let i = find(t, "model.final_conv.1.bias");
                t.remove(i);
            }),
            "final_conv.bias",
        ),
    ];
    for (tag, edit, expected) in cases {
        let dir = export("lift", tag, |_| {});
        let model = dir.join("model.safetensors");
        let bytes = std::fs::read(&model).unwrap();
        let mut tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = SafeTensors::deserialize(&bytes)
            .unwrap()
            .tensors()
            .into_iter()
            .map(|(k, v)| (k, v.dtype(), v.shape().to_vec(), v.data().to_vec()))
            .collect();
        edit(&mut tensors);
        write_tensors(&model, &tensors);
        let err = refusal(&dir, import_policy);
        assert!(
            err.contains("model.safetensors") && err.contains(expected),
            "{tag}: {err}"
        );
    }
}
