//! gym-aloha's cameras as they are (`top`, `angle`, `left_pillar`, `right_pillar`,
//! `front_close`, the wrist cameras), plus a rectified stereo pair centred on `top`: two fixed
//! cameras `top_left` / `top_right` with `top`'s orientation and field of view, `baseline / 2`
//! to either side along its image x axis. `top` tracks the table from 0.8 m above it, so the
//! default 8 cm baseline puts r = baseline / distance at 0.10, inside the paper's best band
//! [0.09, 0.13] (`stereopolicy rig`).
//!
//! And a pair on each gripper (views `left_wrist`, `right_wrist`; cameras `left_wrist_left`,
//! ...): centred where gym-aloha's wrist camera is, with its field of view, mounted rigidly on
//! the gripper in the pose that camera has at the start pose (gym-aloha's own re-aims at its
//! focus keeping the world's up, which a camera screwed to a gripper does not), 3 cm apart: r =
//! 0.10 at its focus 0.29 m away.
//!
//! Rendered without gym-aloha's shadow map and MSAA, as our own scenes are (on a CPU renderer
//! they cost most of the frame).

use std::path::Path;
use std::sync::Arc;

use mujoco_rs::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::START_ARM_POSE;
use crate::depth_sensor::DepthModel;
use crate::render::{Cameras, Image, StereoFrame};
use crate::{Data, SimError};

/// The pair's default baseline (m).
pub const TOP_STEREO_BASELINE_M: f64 = 0.08;
/// The view name of the pair (cameras `top_left`, `top_right`; LeRobot keys
/// `observation.images.top_left` / `top_right`).
pub const TOP_STEREO_VIEW: &str = "top";
/// The wrist pairs' views, each centred on gym-aloha's camera of that name.
pub const WRIST_STEREO_VIEWS: [&str; 2] = ["left_wrist", "right_wrist"];
/// The wrist pairs' baseline (m).
pub const WRIST_STEREO_BASELINE_M: f64 = 0.03;

/// The views rendered for policies and datasets: the pair on `top`, then with `wrist` the
/// pair on each gripper.
pub fn stereo_views(wrist: bool) -> Vec<&'static str> {
    let mut views = vec![TOP_STEREO_VIEW];
    if wrist {
        views.extend(WRIST_STEREO_VIEWS);
    }
    views
}

fn model_error(path: &Path, e: impl std::fmt::Display) -> SimError {
    SimError::Model(format!("{}: {e}", path.display()))
}

/// The model at `path` with the stereo pair on `top` (`baseline_m` wide) and the pair on each
/// gripper added.
pub fn model_with_stereo(path: &Path, baseline_m: f64) -> Result<MjModel, SimError> {
    // `top` and the wrist cameras aim at a body (mode targetbody): their poses at the start pose
    // are where they look.
    let plain = Arc::new(MjModel::from_xml(path).map_err(|e| model_error(path, e))?);
    let mut data = MjData::new(plain.clone());
    data.qpos_mut()[..16].copy_from_slice(&START_ARM_POSE);
    data.forward();
    let mut spec = MjSpec::from_xml(path).map_err(|e| model_error(path, e))?;
    let pairs = std::iter::once((TOP_STEREO_VIEW, baseline_m))
        .chain(WRIST_STEREO_VIEWS.map(|view| (view, WRIST_STEREO_BASELINE_M)));
    for (view, baseline) in pairs {
        let camera = plain
            .name_to_id(MjtObjBase::mjOBJ_CAMERA, view)
            .ok_or_else(|| SimError::MissingCamera(view.into()))?;
        let body = plain.cam_bodyid()[camera] as usize;
        let body_name = plain
            .id_to_name(MjtObjBase::mjOBJ_BODY, body)
            .unwrap_or("world")
            .to_string();
        // the camera's pose in its body's frame: R_b^T R_c and R_b^T (p_c - p_b)
        let (body_rotation, body_position) = match body {
            0 => (IDENTITY, [0.0; 3]),
            _ => (data.xmat()[body], data.xpos()[body]),
        };
        let rotation = transpose_times(&body_rotation, &data.cam_xmat()[camera]);
        let offset: [f64; 3] = std::array::from_fn(|i| data.cam_xpos()[camera][i] - body_position[i]);
        let position = transpose_apply(&body_rotation, &offset);
        // the camera's x axis in its body: the first column of its rotation (row-major)
        let x_axis = [rotation[0], rotation[3], rotation[6]];
        let quat = quaternion(&rotation);
        let fovy = plain.cam_fovy()[camera];
        let parent = match body {
            0 => spec.world_body_mut(),
            _ => spec
                .body_mut(&body_name)
                .ok_or_else(|| SimError::Model(format!("{}: no body `{body_name}`", path.display())))?,
        };
        for (side, sign) in [("left", -0.5), ("right", 0.5)] {
            let pos: [f64; 3] = std::array::from_fn(|i| position[i] + sign * baseline * x_axis[i]);
            parent
                .add_camera()
                .with_name(&format!("{view}_{side}"))
                .with_pos(pos)
                .with_quat(quat)
                .with_fovy(fovy);
        }
    }
    let mut model = spec.compile().map_err(|e| model_error(path, e))?;
    // As our own scenes render: no shadow map (gym-aloha asks for 4096 x 4096) and no MSAA
    // (which also biases depth); on llvmpipe they decide the frame rate.
    let quality = &mut model.vis_mut().quality;
    quality.shadowsize = 0;
    quality.offsamples = 0;
    Ok(model)
}

const IDENTITY: [f64; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

/// a^T b of two row-major 3x3 matrices.
fn transpose_times(a: &[f64; 9], b: &[f64; 9]) -> [f64; 9] {
    std::array::from_fn(|k| {
        let (r, c) = (k / 3, k % 3);
        (0..3).map(|i| a[3 * i + r] * b[3 * i + c]).sum()
    })
}

/// a^T v of a row-major 3x3 matrix.
fn transpose_apply(a: &[f64; 9], v: &[f64; 3]) -> [f64; 3] {
    std::array::from_fn(|r| (0..3).map(|i| a[3 * i + r] * v[i]).sum())
}

/// A rotation matrix (row-major) as MuJoCo's quaternion (w, x, y, z).
fn quaternion(m: &[f64; 9]) -> [f64; 4] {
    let trace = m[0] + m[4] + m[8];
    let q = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        [0.25 * s, (m[7] - m[5]) / s, (m[2] - m[6]) / s, (m[3] - m[1]) / s]
    } else if m[0] > m[4] && m[0] > m[8] {
        let s = (1.0 + m[0] - m[4] - m[8]).sqrt() * 2.0;
        [(m[7] - m[5]) / s, 0.25 * s, (m[1] + m[3]) / s, (m[2] + m[6]) / s]
    } else if m[4] > m[8] {
        let s = (1.0 + m[4] - m[0] - m[8]).sqrt() * 2.0;
        [(m[2] - m[6]) / s, (m[1] + m[3]) / s, 0.25 * s, (m[5] + m[7]) / s]
    } else {
        let s = (1.0 + m[8] - m[0] - m[4]).sqrt() * 2.0;
        [(m[3] - m[1]) / s, (m[2] + m[6]) / s, (m[5] + m[7]) / s, 0.25 * s]
    };
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    q.map(|v| v / n)
}

/// What datasets and policies see of an ALOHA scene: `top` and the stereo pairs of
/// [`stereo_views`], with each pair's left depth as `depth` reads it when depth is asked for.
pub struct AlohaCameras {
    cameras: Cameras,
    /// The depth model and its noise stream (seeded per episode by [`AlohaCameras::reset`]).
    depth: Option<(DepthModel, ChaCha8Rng)>,
}

impl AlohaCameras {
    /// Renders the pairs of `stereo_views(wrist)` at `size` [H, W]; depth through `depth` when
    /// Some.
    pub fn new(
        model: &MjModel,
        size: [usize; 2],
        wrist: bool,
        depth: Option<DepthModel>,
    ) -> Result<Self, SimError> {
        let cameras = Cameras::new(model, &stereo_views(wrist), size, depth.is_some())?;
        if !cameras.can_render() {
            return Err(SimError::NoRenderer);
        }
        Ok(Self {
            cameras,
            depth: depth.map(|model| (model, ChaCha8Rng::seed_from_u64(0))),
        })
    }

    /// Starts the depth noise of episode `seed` (the same noise whenever it is replayed).
    pub fn reset(&mut self, seed: u32) {
        if let Some((_, rng)) = &mut self.depth {
            *rng = ChaCha8Rng::seed_from_u64(u64::from(seed) ^ DEPTH_NOISE_STREAM);
        }
    }

    /// One frame per view of [`stereo_views`], each with its left depth (z-depth in metres, 0
    /// where the sensor has none) when asked for.
    pub fn pairs(&mut self, data: &mut Data) -> Result<Vec<StereoFrame>, SimError> {
        let mut frames = self.cameras.render(data)?;
        if let Some((model, rng)) = &mut self.depth {
            for frame in &mut frames {
                if let Some(depth) = &frame.depth {
                    frame.depth = Some(model.apply(depth, frame.left.width, rng));
                }
            }
        }
        Ok(frames)
    }

    /// gym-aloha's `top` as it is.
    pub fn top(&mut self, data: &mut Data) -> Result<Image, SimError> {
        self.cameras.render_camera(data, "top")
    }
}

/// Keeps the depth noise apart from other streams seeded by the same episode seed.
const DEPTH_NOISE_STREAM: u64 = 0x5eed_de97;
