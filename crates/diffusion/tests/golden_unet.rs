//! ConditionalUnet1D against the PyTorch reference (fixture: tools/golden/make_fixtures.py).
//! Tolerance: max abs error 1e-4 on the output (the reference output is computed in f64).
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::collections::HashMap;

use burn::prelude::*;
use sp_diffusion::{ConditionalUnet1D, UnetArchitecture};
use sp_testing::{Array, fixture_path, load, max_abs_diff, serialize_f32, values};
use sp_weights::WeightSource;

/// The fixture's int8 weights, dequantized, as (PyTorch key, shape, values).
fn reference_state_dict(f: &HashMap<String, Array>) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let mut out: Vec<_> = f
        .iter()
        .filter_map(|(name, codes)| {
            let key = name.strip_prefix("weights.")?;
            let scale = f[&format!("scales.{key}")].values[0];
            let values = codes.values.iter().map(|&q| (q * scale) as f32).collect();
            Some((key.to_string(), codes.shape.clone(), values))
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

fn loaded_model(device: &Device) -> (ConditionalUnet1D, HashMap<String, Array>) {
    let f = load(fixture_path(
        env!("CARGO_MANIFEST_DIR"),
        "unet_cpu_small.safetensors",
    ));
    let bytes = serialize_f32(&reference_state_dict(&f));
    let model = UnetArchitecture::cpu_small()
        .config(2, 8, 16)
        .init(device)
        .expect("valid config")
        .load_reference_state_dict(WeightSource::Bytes(bytes))
        .expect("reference weights load");
    (model, f)
}

#[test]
fn forward_matches_reference() {
    let device = Device::flex();
    let (model, f) = loaded_model(&device);
    assert_eq!(model.num_params(), f["param_count"].values[0] as usize);
    let out = model.forward(
        f["input.sample"].tensor::<3>(&device),
        f["input.timesteps"].tensor::<1>(&device),
        f["input.global_cond"].tensor::<2>(&device),
    );
    let err = max_abs_diff(&values(out), &f["output"].f32());
    eprintln!("UNet forward max abs error vs PyTorch (f64): {err:.3e}");
    assert!(err < 1e-4, "max abs error {err}");
}

#[test]
fn cached_film_agrees_with_uncached() {
    let device = Device::flex();
    let (model, f) = loaded_model(&device);
    let sample = f["input.sample"].tensor::<3>(&device);
    let timesteps = f["input.timesteps"].tensor::<1>(&device);
    let cond = f["input.global_cond"].tensor::<2>(&device);
    let cache = model.prepare_condition(cond.clone());
    let cached = values(model.forward_cached(sample.clone(), timesteps.clone(), &cache));
    let plain = values(model.forward(sample, timesteps, cond));
    let err = max_abs_diff(&cached, &plain);
    assert!(err < 1e-5, "cached vs uncached: {err}");
}

#[test]
fn missing_key_is_named() {
    let device = Device::flex();
    let f = load(fixture_path(
        env!("CARGO_MANIFEST_DIR"),
        "unet_cpu_small.safetensors",
    ));
    let mut dict = reference_state_dict(&f);
    dict.retain(|(k, _, _)| k != "mid_modules.1.cond_encoder.1.weight");
    let err = UnetArchitecture::cpu_small()
        .config(2, 8, 16)
        .init(&device)
        .unwrap()
        .load_reference_state_dict(WeightSource::Bytes(serialize_f32(&dict)))
        .unwrap_err()
        .to_string();
    assert!(err.contains("mid_modules.1.cond_encoder.weight"), "{err}");
}

#[test]
fn wrong_shape_is_named() {
    let device = Device::flex();
    let f = load(fixture_path(
        env!("CARGO_MANIFEST_DIR"),
        "unet_cpu_small.safetensors",
    ));
    // The fixture has G = 8; a model built for G = 9 has wider FiLM inputs.
    let err = UnetArchitecture::cpu_small()
        .config(2, 9, 16)
        .init(&device)
        .unwrap()
        .load_reference_state_dict(WeightSource::Bytes(serialize_f32(&reference_state_dict(&f))))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("cond_encoder") && err.to_lowercase().contains("shape"),
        "{err}"
    );
}
