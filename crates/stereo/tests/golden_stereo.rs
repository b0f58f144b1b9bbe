//! RoPE2D and one Stereo Transformer layer against the PyTorch reference
//! (tools/golden/make_stereo_fixtures.py; outputs computed in f64). Tolerance: max abs 1e-5.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use std::collections::HashMap;

use burn::prelude::*;
use burn::store::{ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
use sp_stereo::layer::LayerRope;
use sp_stereo::{Rope2d, StereoLayer, grid_positions};
use sp_testing::{Array, fixture_path, load, max_abs_diff, serialize_f32, state_dict, values};

fn fixture() -> HashMap<String, Array> {
    load(fixture_path(
        env!("CARGO_MANIFEST_DIR"),
        "stereo_layer.safetensors",
    ))
}

fn pairs(a: &Array) -> Vec<[usize; 2]> {
    a.usize().chunks_exact(2).map(|p| [p[0], p[1]]).collect()
}

#[test]
fn rope_matches_reference() {
    let f = fixture();
    let device = Device::flex();
    let rope = Rope2d::new(8, 100.0).tables(&pairs(&f["rope.positions"]), &device);
    let out = rope.apply(f["rope.input"].tensor(&device));
    let err = max_abs_diff(&values(out), &f["rope.output"].f32());
    assert!(err < 1e-5, "RoPE max abs error {err}");
}

#[test]
fn stereo_layer_matches_reference() {
    let f = fixture();
    let device = Device::flex();
    let mut layer = StereoLayer::new(32, 4, 4, true, &device);
    let bytes = serialize_f32(&state_dict(&f, "weights."));
    let mut store = SafetensorsStore::from_bytes(Some(bytes)).with_from_adapter(PyTorchToBurnAdapter);
    let result = layer.load_from(&mut store).unwrap();
    assert!(
        result.missing.is_empty() && result.unused.is_empty(),
        "missing {:?} unused {:?}",
        result.missing,
        result.unused
    );

    let grid = grid_positions(2, 3);
    let mut left_positions = grid.clone();
    left_positions.insert(0, [0, 0]);
    let rope = Rope2d::new(8, 100.0);
    let (left_tables, right_tables) = (rope.tables(&left_positions, &device), rope.tables(&grid, &device));
    let (l, r) = layer.forward(
        f["layer.left"].tensor(&device),
        f["layer.right"].tensor(&device),
        LayerRope {
            left: &left_tables,
            right: &right_tables,
            in_self_attention: false,
            in_cross_attention: true,
        },
    );
    let (el, er) = (
        max_abs_diff(&values(l), &f["layer.out_left"].f32()),
        max_abs_diff(&values(r), &f["layer.out_right"].f32()),
    );
    eprintln!("stereo layer max abs error: left {el:.2e}, right {er:.2e}");
    assert!(el < 1e-5 && er < 1e-5, "left {el}, right {er}");
}
