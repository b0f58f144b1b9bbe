//! ResNet18-GN, FPN and SpatialSoftmax against the PyTorch reference
//! (tools/golden/make_vision_fixtures.py; torchvision key names; outputs computed in f64).
//! Weights are regenerated from their names (sp_testing::hash_weights). Tolerance: max abs error
//! 1e-4 relative to the largest magnitude of each output.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::collections::HashMap;

use burn::prelude::*;
use sp_testing::{Array, fixture_path, load, load_hashed_weights, max_abs_diff, values};
use sp_vision::{Fpn, NormKind, ResNet18Config, SpatialSoftmax};

const FIXTURE: &str = "vision.safetensors";

fn load_into<M: burn::store::ModuleSnapshot>(module: &mut M, prefix: &str, rules: &[(&str, &str)]) {
    load_hashed_weights(
        module,
        fixture_path(env!("CARGO_MANIFEST_DIR"), FIXTURE),
        prefix,
        rules,
    );
}

fn check(found: Tensor<4>, expected: &Array, what: &str) {
    let expected = expected.f32();
    let scale = expected.iter().fold(0f32, |m, v| m.max(v.abs()));
    let err = max_abs_diff(&values(found), &expected);
    eprintln!("{what}: max abs error {err:.2e} (max magnitude {scale:.2})");
    assert!(err <= 1e-4 * scale.max(1.0), "{what}: {err}");
}

fn fixture() -> HashMap<String, Array> {
    load(fixture_path(env!("CARGO_MANIFEST_DIR"), FIXTURE))
}

#[test]
fn resnet18_gn_fpn_and_spatial_softmax_match_reference() {
    let f = fixture();
    let device = Device::flex();
    let mut resnet = ResNet18Config::standard(NormKind::Group).init(&device);
    load_into(
        &mut resnet,
        "resnet.",
        &[
            (r"\.downsample\.0\.", ".downsample.conv."),
            (r"\.downsample\.1\.", ".downsample.norm."),
        ],
    );
    let feats = resnet.forward(f["input"].tensor(&device));
    for (i, c) in feats.iter().enumerate() {
        check(
            c.clone(),
            &f[&format!("resnet.c{}", i + 2)],
            &format!("ResNet18-GN C{}", i + 2),
        );
    }
    let mut fpn = Fpn::new(&[64, 128, 256, 512], 256, &device);
    load_into(
        &mut fpn,
        "fpn.",
        &[(r"^(inner_blocks|layer_blocks)\.(\d+)\.0\.", "$1.$2.")],
    );
    for (i, p) in fpn.forward(&feats).into_iter().enumerate() {
        check(p, &f[&format!("fpn.p{}", i + 2)], &format!("FPN P{}", i + 2));
    }
    let mut ssm = SpatialSoftmax::new(512, 32, &device);
    load_into(&mut ssm, "spatial_softmax.", &[]);
    let out = ssm.forward(feats[3].clone());
    let err = max_abs_diff(&values(out), &f["spatial_softmax.output"].f32());
    eprintln!("SpatialSoftmax: max abs error {err:.2e}");
    assert!(err < 1e-5, "SpatialSoftmax: {err}");
}

#[test]
fn resnet18_frozen_batchnorm_matches_reference_in_eval_mode() {
    let f = fixture();
    let device = Device::flex();
    let mut resnet = ResNet18Config::standard(NormKind::FrozenBatch).init(&device);
    load_into(
        &mut resnet,
        "resnet_bn.",
        &[
            (r"\.downsample\.0\.", ".downsample.conv."),
            (r"\.downsample\.1\.", ".downsample.norm."),
        ],
    );
    let [_, _, _, c5] = resnet.forward(f["input"].tensor(&device));
    check(c5, &f["resnet_bn.c5"], "ResNet18 frozen-BN C5");
}
