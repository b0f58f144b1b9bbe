//! The PCD-PointNet and DP3 point encoders against their PyTorch references
//! (tools/golden/make_pointnet_fixtures.py: reference_pointnet.py's modules with their own key
//! names, hash weights, outputs computed in f64). Tolerance: 1e-5 relative to the largest output.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use burn::prelude::*;
use sp_testing::{fixture_path, load, load_hashed_weights, max_abs_diff, values};
use sp_vision::{PointNet, PointNetConfig};

#[test]
fn point_encoders_match_their_references() {
    let path = fixture_path(env!("CARGO_MANIFEST_DIR"), "pointnet.safetensors");
    let f = load(path.clone());
    let device = Device::flex();
    let cloud: Tensor<3> = f["cloud"].tensor(&device);
    let [b, n, _] = cloud.dims();
    for (name, config, channels) in [
        ("pcd_pointnet", PointNetConfig::pcd_pointnet(), 6),
        ("dp3", PointNetConfig::dp3(), 3),
    ] {
        let mut net = config.init(&device);
        let rules = PointNet::torch_key_rules(&config);
        let rules: Vec<(&str, &str)> = rules.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
        load_hashed_weights(&mut net, path.clone(), &format!("{name}."), &rules);
        let out = net.forward(cloud.clone().slice([0..b, 0..n, 0..channels]));
        let expected = f[&format!("{name}.output")].f32();
        let scale = expected.iter().fold(0f32, |m, v| m.max(v.abs()));
        let err = max_abs_diff(&values(out), &expected);
        eprintln!("{name}: max abs error {err:.2e} (max magnitude {scale:.2})");
        assert!(err <= 1e-5 * scale.max(1.0), "{name}: {err}");
    }
}
