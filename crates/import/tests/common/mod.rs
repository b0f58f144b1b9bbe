//! The LeRobot fixtures of tools/golden/make_lerobot_diffusion_fixtures.py, made whole.
#![allow(clippy::unwrap_used, clippy::expect_used, dead_code)]

use std::collections::HashMap;
use std::path::PathBuf;

use burn::prelude::*;
use sp_policy::{ObsBatch, ViewFrames};
use sp_testing::{Array, fixture_path, metadata_json, write_hashed_state_dict};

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
