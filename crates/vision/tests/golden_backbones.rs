//! The pretrained backbones against their publishers' own code (tools/golden/
//! make_backbone_fixtures.py: torchvision, timm, transformers and open_clip from PyPI, outputs
//! in float64): each state dict is regenerated from its names and shapes with hash weights and
//! loaded through the layout's key map, so the key maps are tested with the forward passes.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::collections::{BTreeMap, HashMap};
use std::sync::OnceLock;

use burn::prelude::*;
use sp_testing::{Array, fixture_path, hash_weights, load, metadata_json, serialize_f32, values};
use sp_vision::{EdgeNextConfig, Norm2d, NormKind, ResNet18Config, Vit, VitConfig, VitLayout};
use sp_weights::{WeightSource, checkpoint_keys};

fn path() -> std::path::PathBuf {
    fixture_path(env!("CARGO_MANIFEST_DIR"), "backbones.safetensors")
}

fn fixture() -> &'static HashMap<String, Array> {
    static FIXTURE: OnceLock<HashMap<String, Array>> = OnceLock::new();
    FIXTURE.get_or_init(|| load(path()))
}

/// (name, shape) of the state dict the package saved for `case`.
fn shapes(case: &str) -> BTreeMap<String, Vec<usize>> {
    serde_json::from_str(&metadata_json(path(), &format!("weights.{case}"))).unwrap()
}

/// The package's state dict for `case`, with its own key names, as a safetensors file.
fn state_dict(shapes: &BTreeMap<String, Vec<usize>>) -> WeightSource {
    let dict: Vec<_> = shapes
        .iter()
        .map(|(k, shape)| (k.clone(), shape.clone(), hash_weights(k, shape)))
        .collect();
    WeightSource::Bytes(serialize_f32(&dict))
}

/// The fixture's input: uniform in [-1, 1), regenerated from its name.
fn input(case: &str, shape: [usize; 4], device: &Device) -> Tensor<4> {
    let n = shape.iter().product();
    let v: Vec<f32> = hash_weights(&format!("{case}.input"), &[n])
        .iter()
        .map(|x| 10.0 * x)
        .collect();
    Tensor::from_data(TensorData::new(v, shape), device)
}

/// max |ours - theirs| / max |theirs|
fn relative_error(ours: &[f32], theirs: &Array) -> f32 {
    let theirs = theirs.f32();
    assert_eq!(ours.len(), theirs.len());
    let scale = theirs.iter().fold(0f32, |m, v| m.max(v.abs()));
    let diff = ours
        .iter()
        .zip(&theirs)
        .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    diff / scale
}

const STRIDE: usize = 8;

/// features (1, d, gh, gw) -> every STRIDE-th token, (tokens, d) flattened, as the fixture keeps them
fn strided_tokens(features: Tensor<4>) -> Vec<f32> {
    let [b, d, gh, gw] = features.dims();
    let tokens = features.reshape([b, d, gh * gw]).swap_dims(1, 2);
    let v = values(tokens);
    (0..gh * gw)
        .step_by(STRIDE)
        .flat_map(|t| v[t * d..(t + 1) * d].to_vec())
        .collect()
}

fn vit_case(case: &str, config: VitConfig, layout: VitLayout, inputs: &[(&str, usize)]) {
    let device = Device::flex();
    let shapes = shapes(case);
    let source = state_dict(&shapes);
    assert_eq!(
        VitLayout::detect(&checkpoint_keys(&source).unwrap()),
        Some(layout),
        "{case}"
    );
    let model: Vit = config
        .init(&device)
        .unwrap()
        .load_pytorch_weights(source)
        .unwrap();
    for (name, size) in inputs {
        let key = if name.is_empty() {
            case.to_string()
        } else {
            format!("{case}.{name}")
        };
        let out = model.forward(input(&key, [1, 3, *size, *size], &device));
        let expected = &fixture()[&if name.is_empty() {
            format!("{case}.output")
        } else {
            format!("{case}.{name}.output")
        }];
        let err = relative_error(&strided_tokens(out), expected);
        eprintln!("{case} {name} {size}px: max error {err:.2e} of the largest value");
        assert!(err < 1e-4, "{case} {name}: relative error {err}");
    }
}

/// torchvision's ResNet18, and the same network with its BatchNorms folded into the
/// convolutions (as inference runs it), both against torchvision's own output.
#[test]
fn torchvision_resnet18_matches_torchvision_folded_or_not() {
    let device = Device::flex();
    let model = ResNet18Config::standard(NormKind::FrozenBatch)
        .init(&device)
        .load_torchvision_weights(state_dict(&shapes("resnet18")))
        .unwrap();
    let image = input("resnet18", [2, 3, 64, 64], &device);
    let unfolded = model.forward(image.clone());
    let folded = model.fold_batch_norm();
    assert!(matches!(folded.layer4[1].bn2, Norm2d::Folded(_)));
    assert!(folded.layer4[0].downsample.as_ref().unwrap().conv.bias.is_some());
    let folded = folded.forward(image);
    for (name, stages) in [("unfolded", unfolded), ("folded", folded)] {
        for (i, stage) in stages.into_iter().enumerate() {
            let expected = &fixture()[&format!("resnet18.output.c{}", i + 2)];
            assert_eq!(stage.dims().to_vec(), expected.shape);
            let err = relative_error(&values(stage), expected);
            eprintln!(
                "resnet18 {name} C{}: max error {err:.2e} of the largest value",
                i + 2
            );
            assert!(err < 1e-4, "{name} C{}: {err}", i + 2);
        }
    }
}

#[test]
fn timm_edgenext_small_matches_timm() {
    let device = Device::flex();
    let model = EdgeNextConfig::small()
        .init(&device)
        .load_timm_weights(state_dict(&shapes("edgenext")))
        .unwrap();
    assert_eq!(model.stage_channels(), [48, 96, 160, 304]);
    let stages = model.forward(input("edgenext", [2, 3, 64, 64], &device));
    for (i, stage) in stages.into_iter().enumerate() {
        let expected = &fixture()[&format!("edgenext.output.c{}", i + 2)];
        assert_eq!(stage.dims().to_vec(), expected.shape);
        let err = relative_error(&values(stage), expected);
        eprintln!("edgenext C{}: max error {err:.2e} of the largest value", i + 2);
        assert!(err < 1e-4, "C{}: {err}", i + 2);
    }
}

#[test]
fn torchvision_weights_need_frozen_batch_norm() {
    let err = ResNet18Config::standard(NormKind::Group)
        .init(&Device::flex())
        .load_torchvision_weights(state_dict(&shapes("resnet18")))
        .unwrap_err()
        .to_string();
    assert!(err.contains("frozen-batch"), "{err}");
}

#[test]
fn dinov2_hub_layout_matches_timm() {
    let config = VitConfig {
        position_grid: 8,
        ..VitConfig::dinov2_vits14()
    };
    vit_case("dinov2-hub", config, VitLayout::DinoV2Hub, &[("", 112)]);
}

#[test]
fn dinov2_transformers_layout_matches_transformers_with_its_position_resize() {
    vit_case(
        "dinov2-hf",
        VitConfig::dinov2_vits14(),
        VitLayout::DinoV2Hf,
        &[("", 224)],
    );
    let base = VitConfig {
        depth: 2,
        ..VitConfig::dinov2_vitb14()
    };
    vit_case("dinov2-hf-base", base, VitLayout::DinoV2Hf, &[("", 112)]);
}

/// The intermediate blocks the token trunk reads, through the final LayerNorm, against
/// transformers' `hidden_states` normed the same way; a tap one block off is told apart.
#[test]
fn intermediate_block_features_match_transformers_hidden_states() {
    let device = Device::flex();
    let model: Vit = VitConfig::dinov2_vits14()
        .init(&device)
        .unwrap()
        .load_pytorch_weights(state_dict(&shapes("dinov2-hf")))
        .unwrap();
    let x = input("dinov2-hf", [1, 3, 224, 224], &device);
    let taps = model.forward_taps(x.clone(), &[3, 6, 9, 12]);
    for (tap, features) in [3, 6, 9].into_iter().zip(&taps) {
        let expected = &fixture()[&format!("dinov2-hf.taps.{tap}")];
        let err = relative_error(&strided_tokens(features.clone()), expected);
        eprintln!("dinov2-hf after block {tap}: max error {err:.2e} of the largest value");
        assert!(err < 1e-4, "tap {tap}: relative error {err}");
    }
    let last = relative_error(&strided_tokens(taps[3].clone()), &fixture()["dinov2-hf.output"]);
    assert!(last < 1e-4, "after all 12 blocks: {last}");
    let off_by_one = model.forward_taps(x, &[4]).swap_remove(0);
    let err = relative_error(&strided_tokens(off_by_one), &fixture()["dinov2-hf.taps.3"]);
    assert!(err > 1e-2, "block 4 read as block 3: {err}");
}

#[test]
fn openclip_image_tower_of_a_whole_clip_file_matches_open_clip() {
    let config = VitConfig {
        depth: 2,
        ..VitConfig::openclip_vitb16()
    };
    vit_case("openclip", config, VitLayout::OpenClip, &[("", 224)]);
}

#[test]
fn siglip_vision_model_matches_transformers_at_its_size_and_resized() {
    let config = VitConfig {
        depth: 2,
        ..VitConfig::siglip_so400m14()
    };
    vit_case(
        "siglip",
        config,
        VitLayout::SiglipHf,
        &[("native", 384), ("resized", 224)],
    );
}

#[test]
fn a_missing_a_mis_shaped_or_an_unknown_key_is_named() {
    let device = Device::flex();
    let config = VitConfig {
        depth: 2,
        ..VitConfig::siglip_so400m14()
    };
    let mut dict = shapes("siglip");
    dict.remove("vision_model.encoder.layers.1.self_attn.v_proj.bias");
    let err = config
        .init(&device)
        .unwrap()
        .load_pytorch_weights(state_dict(&dict))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("blocks.1.attn.qkv.bias") && err.contains("`v`"),
        "{err}"
    );

    let mut dict = shapes("dinov2-hf");
    dict.insert(
        "encoder.layer.0.attention.attention.extra.weight".into(),
        vec![384, 384],
    );
    let err = VitConfig::dinov2_vits14()
        .init(&device)
        .unwrap()
        .load_pytorch_weights(state_dict(&dict))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("unexpected keys") && err.contains("extra.weight"),
        "{err}"
    );

    // ViT-B weights into a ViT-S
    let err = VitConfig {
        depth: 2,
        ..VitConfig::dinov2_vits14()
    }
    .init(&device)
    .unwrap()
    .load_pytorch_weights(state_dict(&shapes("dinov2-hf-base")))
    .unwrap_err()
    .to_string();
    assert!(err.contains("shape"), "{err}");

    let err = VitConfig::dinov2_vits14()
        .init(&device)
        .unwrap()
        .load_pytorch_weights(state_dict(&shapes("resnet18")))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("not a ViT checkpoint of a known layout") && err.contains("bn1"),
        "{err}"
    );
}

/// A half-precision file is refused by key before anything loads.
#[test]
fn half_precision_weights_are_refused_naming_the_tensor() {
    use safetensors::tensor::{Dtype, TensorView};
    let data = vec![0u8; 2 * 384 * 1152];
    let view = TensorView::new(Dtype::F16, vec![1152, 384], &data).unwrap();
    let bytes = safetensors::serialize([("blocks.0.attn.qkv.weight", view)], None).unwrap();
    let err = VitConfig::dinov2_vits14()
        .init(&Device::flex())
        .unwrap()
        .load_pytorch_weights(WeightSource::Bytes(bytes))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("`blocks.0.attn.qkv.weight` is F16") && err.contains("float32"),
        "{err}"
    );
}
