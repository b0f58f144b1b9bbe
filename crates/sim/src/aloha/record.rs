//! ALOHA demonstrations as LeRobot episodes, with LeRobot's aloha key names
//! (`observation.images.top`, `observation.state` and `action`, 14-D, 50 fps) plus the stereo
//! pair on `top` (`observation.images.top_left` / `top_right`, calibrated) and, with the wrist
//! pairs, `observation.images.left_wrist_left` ... `right_wrist_right`, so LeRobot's own
//! tools read them and our stereo policies train on them.

use sp_data::lerobot::Side;
use sp_data::lerobot::keys::{camera_name, depth_key, image_key};
use sp_data::{CameraSpec, DatasetSpec, DepthImage, Episode, Frame, StereoCalibration};

use super::cameras::{AlohaCameras, TOP_STEREO_VIEW, stereo_views};
use super::expert::scripted_episode;
use super::{AlohaEnv, AlohaTask};
use crate::SimError;
use crate::rig::Intrinsics;

/// LeRobot's aloha motor names, per arm (left first): `observation.state` and `action`.
pub const MOTOR_NAMES: [&str; 14] = [
    "left_waist",
    "left_shoulder",
    "left_elbow",
    "left_forearm_roll",
    "left_wrist_angle",
    "left_wrist_rotate",
    "left_gripper",
    "right_waist",
    "right_shoulder",
    "right_elbow",
    "right_forearm_roll",
    "right_wrist_angle",
    "right_wrist_rotate",
    "right_gripper",
];

/// gym-aloha's camera, as LeRobot's aloha datasets store it.
pub const TOP_KEY: &str = "observation.images.top";

/// A camera's pose in the world as a 4x4 row-major matrix in OpenCV axes (x right, y down, z
/// forward) from MuJoCo's (x right, y up, looking along -z).
fn world_from_camera(position: [f64; 3], rotation: [f64; 9]) -> [[f64; 4]; 4] {
    let mut m = [[0.0; 4]; 4];
    for (r, row) in m.iter_mut().take(3).enumerate() {
        row[0] = rotation[3 * r];
        row[1] = -rotation[3 * r + 1];
        row[2] = -rotation[3 * r + 2];
        row[3] = position[r];
    }
    m[3][3] = 1.0;
    m
}

/// The dataset spec of ALOHA episodes rendered at `size` [H, W] from `env`'s cameras: `top`,
/// then the pairs of [`stereo_views`]`(wrist)`, with each pair's left depth
/// (`observation.depth.<view>_left`) when `depth`. The wrist pairs move with the grippers, so
/// their calibration has no pose in the world.
pub fn dataset_spec(
    env: &AlohaEnv,
    size: [usize; 2],
    wrist: bool,
    depth: bool,
) -> Result<DatasetSpec, SimError> {
    let (data, model) = (env.data(), env.data().model());
    let camera = |name: &str| {
        model
            .name_to_id(mujoco_rs::prelude::MjtObjBase::mjOBJ_CAMERA, name)
            .ok_or_else(|| SimError::MissingCamera(name.to_string()))
    };
    let stereo = |key: String, view: &str, side: Side| -> Result<CameraSpec, SimError> {
        let id = camera(&camera_name(view, side))?;
        let k = Intrinsics::from_fovy(model.cam_fovy()[id], size[1], size[0]);
        // the pair's own baseline (AlohaEnv::with_baseline may have chosen another than the default)
        let (l, r) = (
            camera(&camera_name(view, Side::Left))?,
            camera(&camera_name(view, Side::Right))?,
        );
        let b = (0..3)
            .map(|i| (data.cam_xpos()[r][i] - data.cam_xpos()[l][i]).powi(2))
            .sum::<f64>()
            .sqrt();
        Ok(CameraSpec {
            key,
            size,
            calibration: Some(StereoCalibration {
                view: view.into(),
                side,
                pair: image_key(view, side.other()),
                baseline_m: b,
                intrinsics: [k.fx, k.fy, k.cx, k.cy],
                left_from_right: [
                    [1.0, 0.0, 0.0, b],
                    [0.0, 1.0, 0.0, 0.0],
                    [0.0, 0.0, 1.0, 0.0],
                    [0.0, 0.0, 0.0, 1.0],
                ],
                world_from_camera: (view == TOP_STEREO_VIEW)
                    .then(|| world_from_camera(data.cam_xpos()[id], data.cam_xmat()[id])),
            }),
            storage: Default::default(),
        })
    };
    let views = stereo_views(wrist);
    let mut cameras = vec![CameraSpec {
        key: TOP_KEY.into(),
        size,
        calibration: None,
        storage: Default::default(),
    }];
    for view in &views {
        for side in [Side::Left, Side::Right] {
            cameras.push(stereo(image_key(view, side), view, side)?);
        }
    }
    let depth_cameras = match depth {
        true => views
            .iter()
            .map(|view| stereo(depth_key(view), view, Side::Left))
            .collect::<Result<_, _>>()?,
        false => Vec::new(),
    };
    Ok(DatasetSpec {
        fps: (1.0 / super::CONTROL_DT).round() as u32,
        robot_type: super::ROBOT_TYPE.into(),
        cameras,
        depth_cameras,
        state_names: MOTOR_NAMES.map(String::from).to_vec(),
        action_names: MOTOR_NAMES.map(String::from).to_vec(),
    })
}

/// The scripted expert's episode on `seed` rendered with `cameras` (made for `env`'s model),
/// or None when the expert failed (such episodes are not kept). Each frame holds the
/// observation and the action the expert took from it.
pub fn expert_episode(
    env: &mut AlohaEnv,
    cameras: &mut AlohaCameras,
    seed: u32,
) -> Result<Option<Episode>, SimError> {
    let script = scripted_episode(env, seed)?;
    if !script.success() {
        return Ok(None);
    }
    env.reset(seed);
    cameras.reset(seed);
    let mut frames = Vec::with_capacity(script.actions.len());
    for (t, action) in script.actions.iter().enumerate() {
        let mut images = vec![cameras.top(env.data_mut())?];
        let mut depths = Vec::new();
        for pair in cameras.pairs(env.data_mut())? {
            if let Some(d) = &pair.depth {
                depths.push(DepthImage::from_metres(pair.left.width, pair.left.height, d));
            }
            images.extend([pair.left, pair.right]);
        }
        frames.push(Frame {
            images,
            depths,
            state: env.qpos().to_vec(),
            action: action.to_vec(),
            timestamp: t as f32 * super::CONTROL_DT as f32,
        });
        env.step(action)?;
    }
    Ok(Some(Episode {
        task: instruction(env.task()).into(),
        frames,
    }))
}

/// The task's instruction (LeRobot's aloha datasets carry one task string).
pub fn instruction(task: AlohaTask) -> &'static str {
    match task {
        AlohaTask::TransferCube => "Pick up the cube with the right arm and transfer it to the left arm.",
        AlohaTask::Insertion => "Insert the peg into the socket.",
    }
}
