//! An imported LeRobot policy behind our openpi server: a client names the cameras with
//! LeRobot's keys, sends a stacked history and gets the policy's actions; the constant action
//! dimension comes back as LeRobot unnormalises it (its minimum).
#![allow(clippy::unwrap_used)]

mod common;

use burn::prelude::*;
use common::{checkpoint, expected};
use rmpv::Value;
use sp_import::import_lerobot;
use sp_policy::{StepInputs, ViewImages};
use sp_serve::{ObservationMapping, PolicyClient, ServerConfig, spawn};

#[test]
fn serve_runs_an_imported_lerobot_policy() {
    let dir = checkpoint("default", "serve", |_| {});
    let imported = import_lerobot(&dir, &Device::flex()).unwrap();
    let policy = imported
        .policy
        .with_scheduler(sp_diffusion::SchedulerConfig::ddim(4))
        .unwrap();
    let mapping = ObservationMapping::for_policy(&policy, &imported.cameras).unwrap();
    assert_eq!(
        mapping.expected_keys(),
        [
            "observation.images.top",
            "observation.images.wrist",
            "observation.state"
        ]
    );
    let server = spawn(
        policy,
        mapping.clone(),
        ServerConfig {
            port: 0,
            ..ServerConfig::default()
        },
    )
    .unwrap();
    let mut client = PolicyClient::connect(&format!("ws://{}", server.addr), None).unwrap();
    let keys: Vec<&str> = match &client.metadata {
        Value::Map(entries) => entries
            .iter()
            .find(|(k, _)| k.as_str() == Some("image_keys"))
            .and_then(|(_, v)| v.as_array())
            .unwrap()
            .iter()
            .filter_map(Value::as_str)
            .collect(),
        other => panic!("metadata {other}"),
    };
    assert_eq!(keys, ["observation.images.top", "observation.images.wrist"]);

    // The fixture's first sample: images (N, B, To, 3, H, W) as (H, W, 3) frames.
    let expected = expected("default");
    let images = &expected["images"];
    let [n, b, to, c, h, w] = images.shape[..] else {
        panic!()
    };
    let state = expected["state"].f32();
    let ds = state.len() / (b * to);
    let frame = |camera: usize, t: usize| -> Vec<u8> {
        let base = ((camera * b) * to + t) * c * h * w;
        (0..h * w * c)
            .map(|i| {
                let (pixel, channel) = (i / c, i % c);
                images.values[base + channel * h * w + pixel] as u8
            })
            .collect()
    };
    let steps: Vec<StepInputs> = (0..to)
        .map(|t| StepInputs {
            views: (0..n)
                .map(|camera| ViewImages {
                    left: frame(camera, t),
                    right: None,
                    depth: None,
                })
                .collect(),
            state: state[t * ds..(t + 1) * ds].to_vec(),
        })
        .collect();
    let reply = client.infer(&mapping.message(&steps, Some(7))).unwrap();
    assert_eq!(reply.actions.len(), 8, "Ta actions");
    let action_min = read_action_min(&dir);
    for action in &reply.actions {
        assert_eq!(action.len(), 3);
        assert!(action.iter().all(|v| v.is_finite()), "{action:?}");
        assert!(
            (action[2] - action_min[2]).abs() < 1e-6,
            "constant dimension {action:?} vs {action_min:?}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `action.min` of the post-processor's statistics.
fn read_action_min(dir: &std::path::Path) -> Vec<f32> {
    let stats = sp_testing::load(dir.join("policy_postprocessor_step_0_unnormalizer_processor.safetensors"));
    stats["action.min"].f32()
}
