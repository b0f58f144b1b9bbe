//! What the import tests share: the LeRobot fixtures of
//! tools/golden/make_lerobot_diffusion_fixtures.py made whole, a fixture's observation and
//! noise, the parity check and refusals.
#![allow(clippy::unwrap_used, clippy::expect_used, dead_code)]

use std::collections::HashMap;
use std::path::PathBuf;

use burn::prelude::*;
use sp_diffusion::GivenNoise;
use sp_import::{ImportError, Imported};
use sp_policy::{ObsBatch, ViewFrames};
use sp_testing::{Array, fixture_path, max_abs_diff, metadata_json, write_hashed_state_dict};

/// Every parity check's bound on max |ours - theirs|.
pub const TOLERANCE: f32 = 1e-4;

/// `ours` against `reference` (what `source` computed), within [`TOLERANCE`].
pub fn check(source: &str, what: &str, ours: &[f32], reference: &[f32]) {
    assert_eq!(ours.len(), reference.len(), "{what}: lengths");
    let diff = max_abs_diff(ours, reference);
    println!(
        "{what}: max |ours - {source}| = {diff:.3e} over {} values",
        ours.len()
    );
    assert!(diff < TOLERANCE, "{what}: {diff}");
}

/// The fixture's sampling noise: x_T and, for DDPM, each step's noise as the source drew it.
pub fn given_noise(expected: &HashMap<String, Array>, device: &Device) -> GivenNoise {
    let steps = expected.get("noise_steps").map_or_else(Vec::new, |all| {
        let tensor: Tensor<4> = all.tensor(device);
        let [n, b, t, a] = tensor.dims();
        (0..n)
            .map(|i| {
                tensor
                    .clone()
                    .slice([i..i + 1, 0..b, 0..t, 0..a])
                    .reshape([b, t, a])
            })
            .collect()
    });
    GivenNoise {
        initial: expected["noise_initial"].tensor(device),
        steps,
    }
}

/// The error `import` gives for the folder `dir` (removed after).
pub fn refusal(
    dir: &std::path::Path,
    import: fn(&std::path::Path, &Device) -> Result<Imported, ImportError>,
) -> String {
    let err = import(dir, &Device::flex()).unwrap_err();
    let _ = std::fs::remove_dir_all(dir);
    err.to_string()
}

/// Metadata `key` of fixture `name`'s expected.safetensors.
pub fn fixture_metadata(name: &str, key: &str) -> String {
    metadata_json(
        fixture_path(
            env!("CARGO_MANIFEST_DIR"),
            &format!("lerobot-{name}/expected.safetensors"),
        ),
        key,
    )
}

/// A copy of fixture `name` with `model.safetensors` written back from the weight names, in a
/// fresh folder; `edit` may change config.json first.
pub fn checkpoint(name: &str, tag: &str, edit: impl FnOnce(&mut serde_json::Value)) -> PathBuf {
    let fixture = fixture_path(env!("CARGO_MANIFEST_DIR"), &format!("lerobot-{name}"));
    let dir = std::env::temp_dir().join(format!("sp-import-{name}-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for entry in std::fs::read_dir(&fixture).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, dir.join(path.file_name().unwrap())).unwrap();
    }
    write_hashed_state_dict(
        &dir.join("model.safetensors"),
        &metadata_json(fixture.join("expected.safetensors"), "weights"),
    );
    let config_path = dir.join("config.json");
    let mut config: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&config_path).unwrap()).unwrap();
    edit(&mut config);
    std::fs::write(&config_path, serde_json::to_string_pretty(&config).unwrap()).unwrap();
    dir
}

pub fn expected(name: &str) -> HashMap<String, Array> {
    sp_testing::load(fixture_path(
        env!("CARGO_MANIFEST_DIR"),
        &format!("lerobot-{name}/expected.safetensors"),
    ))
}

/// The fixture's observation: images (N, B, To, 3, H, W) uint8 as our [-1, 1] pixels.
pub fn observation(expected: &HashMap<String, Array>, device: &Device) -> ObsBatch {
    let images = &expected["images"];
    let [n, b, to, c, h, w] = images.shape[..] else {
        panic!("images shape {:?}", images.shape)
    };
    let per_camera = b * to * c * h * w;
    let views = (0..n)
        .map(|i| {
            let pixels: Vec<f32> = images.values[i * per_camera..(i + 1) * per_camera]
                .iter()
                .map(|&u| u as f32 / 127.5 - 1.0)
                .collect();
            ViewFrames::new(
                Tensor::from_data(TensorData::new(pixels, [b, to, c, h, w]), device),
                None,
            )
        })
        .collect();
    ObsBatch {
        views,
        state: expected["state"].tensor(device),
    }
}
