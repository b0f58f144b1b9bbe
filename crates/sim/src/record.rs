//! Expert demonstrations as dataset episodes, and the dataset spec of an env configuration.

use sp_data::lerobot::Side;
use sp_data::lerobot::keys::{depth_key, image_key};
use sp_data::{CameraSpec, DatasetSpec, DepthImage, Episode, Frame, StereoCalibration};

use crate::pose::POSE_NAMES;
use crate::scene::wrist_pair;
use crate::{Env, EnvConfig, SimError, StereoPair};

/// `fixed`: the pair does not move in the world (its extrinsics are stored).
fn calibration(view: &str, side: Side, pair: &StereoPair, fixed: bool) -> StereoCalibration {
    let k = pair.intrinsics;
    let pose = match side {
        Side::Left => pair.left,
        Side::Right => pair.right,
    };
    StereoCalibration {
        view: view.into(),
        side,
        pair: image_key(view, side.other()),
        baseline_m: pair.baseline_m,
        intrinsics: [k.fx, k.fy, k.cx, k.cy],
        left_from_right: pair.left_from_right(),
        world_from_camera: fixed.then(|| pose.pinhole(&k).world_from_camera),
    }
}

/// Cameras (left, right per view), depth streams (the left camera of each view, when `config`
/// renders depth), state and action names, fps of datasets recorded with `config`.
pub fn dataset_spec(config: &EnvConfig) -> DatasetSpec {
    let external = StereoPair::external(&config.rig);
    let camera = |key: String, view: &str, side: Side| {
        let calibration = if view == crate::scene::WRIST_VIEW {
            calibration(view, side, &wrist_pair(external.intrinsics), false)
        } else {
            calibration(view, side, &external, true)
        };
        CameraSpec {
            key,
            size: config.rig.image_size,
            calibration: Some(calibration),
            storage: Default::default(),
        }
    };
    let views = config.views();
    let cameras = views
        .iter()
        .flat_map(|view| [Side::Left, Side::Right].map(|side| camera(image_key(view, side), view, side)))
        .collect();
    let depth_cameras = if config.depth {
        views
            .iter()
            .map(|view| camera(depth_key(view), view, Side::Left))
            .collect()
    } else {
        Vec::new()
    };
    let names = |prefix: &str| POSE_NAMES.iter().map(|n| format!("{prefix}{n}")).collect();
    DatasetSpec {
        fps: config.control_hz.round() as u32,
        robot_type: "stereopolicy-floating-gripper".into(),
        cameras,
        depth_cameras,
        state_names: names("ee_"),
        action_names: names("target_"),
    }
}

/// The expert's episode on `seed`, or None when the expert failed (such episodes are not kept).
/// Each frame holds the observation and the action taken from it; after success one more frame
/// holds the final pose.
pub fn expert_episode(env: &mut Env) -> Result<Option<Episode>, SimError> {
    let config = env.config().clone();
    let mut observation = env.observe()?;
    let mut frames = Vec::new();
    let frame = |obs: &crate::Observation, action: [f32; crate::pose::POSE_DIM], t: usize| Frame {
        images: obs
            .frames
            .iter()
            .flat_map(|f| [f.left.clone(), f.right.clone()])
            .collect(),
        depths: obs
            .frames
            .iter()
            .filter_map(|f| {
                let d = f.depth.as_ref()?;
                Some(DepthImage::from_metres(f.left.width, f.left.height, d))
            })
            .collect(),
        state: obs.state.to_vec(),
        action: action.to_vec(),
        timestamp: t as f32 / config.control_hz as f32,
    };
    loop {
        let action = env.expert_action();
        frames.push(frame(&observation, action, frames.len()));
        let outcome = env.step(&action)?;
        observation = outcome.observation;
        if outcome.done {
            if !outcome.success {
                return Ok(None);
            }
            frames.push(frame(&observation, action, frames.len()));
            return Ok(Some(Episode {
                task: env.instruction().to_string(),
                frames,
            }));
        }
    }
}
