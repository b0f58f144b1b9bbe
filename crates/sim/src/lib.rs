//! The built-in benchmark: MuJoCo scenes with an external stereo rig (and optionally a wrist
//! stereo rig), a floating parallel-jaw gripper, tasks with scripted experts, rendering.
//!
//! - [`rig`]: rectified stereo pairs, named viewing angles, intrinsics; [`vec3`]: their math.
//! - [`scene`]: the MJCF of a scene.
//! - [`pose`]: the 10-number action/state layout (position, rotation 6D, gripper).
//! - [`render`]: EGL rendering (RGB, depth) and ray-cast depth/segmentation.
//! - [`tasks`]: what to do, how an expert does it, when it succeeded.
//! - [`env`]: reset from a seed, step with an action, observe.
//! - [`depth_sensor`]: depth as a depth camera reads it (range, noise, edge dropouts).
//! - [`material`]: glass and steel variants of a task's object (holes in sensor depth).
//! - [`point_cloud`]: camera poses from the simulation, as the calibration point clouds use.
//! - [`record`]: expert episodes and the dataset spec (LeRobot keys, calibration).
//! - [`aloha`]: LeRobot's ALOHA tasks (two ViperX arms) from gym-aloha's own models.

use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel};

pub mod aloha;
pub mod depth_sensor;
pub mod env;
pub mod material;
pub mod point_cloud;
pub mod pose;
pub mod record;
pub mod render;
pub mod rig;
pub mod scene;
pub mod sheet;
pub mod tasks;
pub mod test_support;
pub mod vec3;

pub use env::{Env, EnvConfig, Observation, StepOutcome};
pub use render::{Image, StereoFrame};
pub use rig::{RigConfig, StereoPair, ViewAngle};
pub use tasks::TaskKind;

/// Simulation data of one model (shared by the env and its tasks).
pub type Data = MjData<Arc<MjModel>>;

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("MuJoCo rejected the scene: {0}")]
    Model(String),
    #[error("no camera named `{0}` in the scene")]
    MissingCamera(String),
    #[error(
        "offscreen rendering is unavailable (EGL not found); install libegl1 libegl-mesa0 libgl1-mesa-dri (tools/setup.sh does)"
    )]
    NoRenderer,
    #[error("rendering failed: {0}")]
    Render(String),
    #[error("action {name}: {reason}")]
    BadAction { name: String, reason: String },
    #[error("could not place the task's objects in 1000 tries")]
    Placement,
    #[error("{0}")]
    MissingAssets(String),
}
