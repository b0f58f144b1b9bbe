//! RGBD-3DDA's lifting and head against their PyTorch reference
//! (tools/golden/make_rgbd_3dda_fixtures.py: reference_rgbd_3dda.py, written independently,
//! hash weights, outputs in f64): token centres lifted to the world through a tilted camera,
//! tokens without a depth return left out of the pool, a sample without any pooled to zeros.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use burn::nn::LinearConfig;
use burn::prelude::*;
use sp_data::point_cloud::PinholeCamera;
use sp_policy::encoder::{LiftedTokenHead, ViewCamera, lift_tokens};
use sp_testing::{fixture_path, load, load_hashed_weights, max_abs_diff, metadata_json, values};

#[test]
fn lifting_and_head_match_the_reference() {
    let path = fixture_path(env!("CARGO_MANIFEST_DIR"), "rgbd_3dda.safetensors");
    let f = load(path.clone());
    let device = Device::flex();
    let camera = ViewCamera {
        view: 0,
        camera: PinholeCamera {
            intrinsics: serde_json::from_str(&metadata_json(path.clone(), "intrinsics")).unwrap(),
            world_from_camera: serde_json::from_str(&metadata_json(path.clone(), "world_from_camera"))
                .unwrap(),
        },
    };
    let (xyz, valid) = lift_tokens(f["depth"].tensor(&device), &camera, [3, 4], 4);
    let err = max_abs_diff(&values(xyz.clone()), &f["xyz"].f32());
    eprintln!("lifted xyz: max abs error {err:.2e} m");
    assert!(err < 1e-6, "xyz {err}");
    assert_eq!(values(valid.clone()), f["valid"].f32());

    let mut head = LiftedTokenHead {
        mlp: vec![
            LinearConfig::new(11, 16).init(&device),
            LinearConfig::new(16, 16).init(&device),
        ],
        projection: LinearConfig::new(16, 12).init(&device),
    };
    load_hashed_weights(&mut head, path, "head.", &[(r"^mlp\.2\.", "mlp.1.")]);
    let features: Tensor<4> = f["features"].tensor(&device);
    let [n, c, th, tw] = features.dims();
    let tokens = Tensor::cat(vec![features.reshape([n, c, th * tw]).swap_dims(1, 2), xyz], 2);
    let out = values(head.forward(tokens, valid));
    let expected = f["output"].f32();
    let scale = expected.iter().fold(0f32, |m, v| m.max(v.abs()));
    let err = max_abs_diff(&out, &expected);
    eprintln!("head: max abs error {err:.2e} (max magnitude {scale:.2})");
    assert!(err <= 1e-5 * scale.max(1.0), "head {err}");
}
