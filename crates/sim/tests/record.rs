//! An expert episode recorded with depth survives the LeRobot round trip: images bit for bit,
//! depth to the millimetre of what the renderer measured.
#![allow(clippy::unwrap_used)] // a failing unwrap is a failing test

use sp_data::lerobot::keys::depth_key;
use sp_data::{LeRobotDataset, LeRobotWriter};
use sp_sim::record::{dataset_spec, expert_episode};
use sp_sim::{Env, EnvConfig, TaskKind};

#[test]
fn a_recorded_episode_with_depth_reads_back_to_the_millimetre() {
    let config = EnvConfig {
        depth: true,
        wrist: true,
        ..EnvConfig::new(TaskKind::Reach)
    };
    let mut env = Env::new(&config, 3).unwrap();
    if !sp_sim::test_support::renders_or_skip(&env) {
        return;
    }
    let rendered = env.observe().unwrap();
    let episode = expert_episode(&mut env).unwrap().unwrap();
    let spec = dataset_spec(&config);
    let depth_keys: Vec<&str> = spec.depth_cameras.iter().map(|c| c.key.as_str()).collect();
    assert_eq!(depth_keys, [depth_key("front"), depth_key("wrist")]);

    let dir = std::env::temp_dir().join(format!("sp-sim-record-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut writer = LeRobotWriter::create(&dir, spec.clone()).unwrap();
    writer.add_episode(&episode).unwrap();
    let root = writer.finish().unwrap();
    let ds = LeRobotDataset::open(&root, None).unwrap();
    assert_eq!(ds.spec, spec);
    assert_eq!(ds.episodes[0], episode);

    // The first frame's stored depth against the renderer's metres: within half a millimetre
    // where something was hit, and the hits are most of the image (table, target, gripper).
    let stored = &ds.episodes[0].frames[0].depths;
    for (view, frame) in rendered.frames.iter().enumerate() {
        let metres = frame.depth.as_ref().unwrap();
        let mut hits = 0;
        for (m, s) in metres.iter().zip(stored[view].metres()) {
            if let Some(s) = s {
                assert!(
                    (s - f64::from(*m)).abs() <= 0.0005 + 1e-9,
                    "view {view}: stored {s} m, rendered {m} m"
                );
                hits += 1;
            }
        }
        assert!(
            hits > metres.len() / 2,
            "view {view}: {hits} of {} pixels have depth",
            metres.len()
        );
    }
    std::fs::remove_dir_all(&root).unwrap();
}
