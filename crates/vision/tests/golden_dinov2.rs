//! DINOv2 against the PyTorch reference (tools/golden/make_dinov2_fixtures.py, which mirrors the
//! public facebookresearch/dinov2 code; outputs computed in f64), and the key mapping of the
//! public ViT-S/14 checkpoint on a synthetic file with its key names and shapes.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::collections::HashMap;

use burn::prelude::*;
use sp_testing::{Array, fixture_path, load, max_abs_diff, serialize_f32, state_dict, values};
use sp_vision::VitConfig;
use sp_weights::WeightSource;

fn fixture() -> HashMap<String, Array> {
    load(fixture_path(
        env!("CARGO_MANIFEST_DIR"),
        "dinov2_tiny.safetensors",
    ))
}

fn tiny() -> VitConfig {
    VitConfig {
        dim: 32,
        depth: 2,
        heads: 2,
        mlp_hidden: 128,
        position_grid: 4,
        ..VitConfig::dinov2_vits14()
    }
}

/// Patch features within 1e-4 (max abs) of the reference, on the stored 4x4 grid and on a 3x5
/// grid that needs the bicubic position-embedding resize.
#[test]
fn tiny_dinov2_matches_reference() {
    let f = fixture();
    let device = Device::flex();
    let bytes = serialize_f32(&state_dict(&f, "weights."));
    let model = tiny()
        .init(&device)
        .unwrap()
        .load_pytorch_weights(WeightSource::Bytes(bytes))
        .unwrap();
    for case in ["square", "resized"] {
        let out = model.forward(f[&format!("{case}.input")].tensor(&device));
        let expected = &f[&format!("{case}.output")];
        assert_eq!(out.dims().to_vec(), expected.shape, "{case}");
        let err = max_abs_diff(&values(out), &expected.f32());
        eprintln!("dinov2 {case}: max abs error {err:.2e}");
        assert!(err < 1e-4, "{case}: max abs error {err}");
    }
}

/// (key, shape) of every tensor of the public `dinov2_vits14_pretrain.pth`.
fn vit_small_keys() -> Vec<(String, Vec<usize>)> {
    let d = 384;
    let mut keys = vec![
        ("cls_token".to_string(), vec![1, 1, d]),
        ("pos_embed".to_string(), vec![1, 1 + 37 * 37, d]),
        ("mask_token".to_string(), vec![1, d]),
        ("patch_embed.proj.weight".to_string(), vec![d, 3, 14, 14]),
        ("patch_embed.proj.bias".to_string(), vec![d]),
        ("norm.weight".to_string(), vec![d]),
        ("norm.bias".to_string(), vec![d]),
    ];
    for i in 0..12 {
        for (name, shape) in [
            ("norm1.weight", vec![d]),
            ("norm1.bias", vec![d]),
            ("attn.qkv.weight", vec![3 * d, d]),
            ("attn.qkv.bias", vec![3 * d]),
            ("attn.proj.weight", vec![d, d]),
            ("attn.proj.bias", vec![d]),
            ("ls1.gamma", vec![d]),
            ("norm2.weight", vec![d]),
            ("norm2.bias", vec![d]),
            ("mlp.fc1.weight", vec![4 * d, d]),
            ("mlp.fc1.bias", vec![4 * d]),
            ("mlp.fc2.weight", vec![d, 4 * d]),
            ("mlp.fc2.bias", vec![d]),
            ("ls2.gamma", vec![d]),
        ] {
            keys.push((format!("blocks.{i}.{name}"), shape));
        }
    }
    keys
}

/// A synthetic checkpoint: each tensor filled with a ramp offset by its key's index.
fn synthetic(keys: &[(String, Vec<usize>)]) -> Vec<u8> {
    let dict: Vec<_> = keys
        .iter()
        .enumerate()
        .map(|(i, (name, shape))| {
            let n: usize = shape.iter().product();
            let ramp = (0..n).map(|j| i as f32 + (j % 1000) as f32 * 1e-3).collect();
            (name.clone(), shape.clone(), ramp)
        })
        .collect();
    serialize_f32(&dict)
}

#[test]
fn public_vit_small_checkpoint_keys_load() {
    let device = Device::flex();
    let keys = vit_small_keys();
    let total: usize = keys.iter().map(|(_, s)| s.iter().product::<usize>()).sum();
    assert_eq!(
        total, 22_056_576,
        "ViT-S/14 tensor count of the public checkpoint"
    );
    let model = VitConfig::dinov2_vits14()
        .init(&device)
        .unwrap()
        .load_pytorch_weights(WeightSource::Bytes(synthetic(&keys)))
        .unwrap();
    // fc1 of block 0: PyTorch (out 1536, in 384) lands transposed as burn's (in, out).
    let index = keys
        .iter()
        .position(|(k, _)| k == "blocks.0.mlp.fc1.weight")
        .unwrap() as f32;
    let w = values(model.blocks[0].mlp.fc1.weight.val());
    assert_eq!(model.blocks[0].mlp.fc1.weight.dims(), [384, 1536]);
    // element (in 1, out 0) is PyTorch's [0][1], ramp position 1
    assert!((w[1536] - (index + 1e-3)).abs() < 1e-6, "{}", w[1536]);
    let gamma = keys.iter().position(|(k, _)| k == "blocks.11.ls2.gamma").unwrap() as f32;
    assert!((values(model.blocks[11].ls2.as_ref().unwrap().gamma.val())[0] - gamma).abs() < 1e-6);
    // The public 37x37 grid is resized to a 224 px input's 16x16 grid.
    let out = model.forward(Tensor::zeros([1, 3, 224, 224], &device));
    assert_eq!(out.dims(), [1, 384, 16, 16]);
}

#[test]
fn a_checkpoint_missing_a_key_or_with_a_wrong_shape_is_refused_by_name() {
    let device = Device::flex();
    let mut keys = vit_small_keys();
    keys.retain(|(k, _)| k != "blocks.7.ls1.gamma");
    let err = VitConfig::dinov2_vits14()
        .init(&device)
        .unwrap()
        .load_pytorch_weights(WeightSource::Bytes(synthetic(&keys)))
        .unwrap_err()
        .to_string();
    assert!(err.contains("blocks.7.ls1.gamma"), "{err}");

    let mut keys = vit_small_keys();
    keys.iter_mut().find(|(k, _)| k == "pos_embed").unwrap().1 = vec![1, 1 + 16 * 16, 384];
    let err = VitConfig::dinov2_vits14()
        .init(&device)
        .unwrap()
        .load_pytorch_weights(WeightSource::Bytes(synthetic(&keys)))
        .unwrap_err()
        .to_string();
    assert!(err.contains("pos_embed"), "{err}");
}
