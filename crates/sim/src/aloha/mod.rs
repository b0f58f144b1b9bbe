//! LeRobot's ALOHA simulation tasks (gym-aloha 0.1.5): two ViperX 300 6-DoF arms on a table,
//! bimanual `transfer-cube` (the right arm picks a cube, the left takes it over) and
//! `insertion` (one arm's peg into the other's socket), from gym-aloha's own MuJoCo models (see
//! [`assets`]), with its initial-state randomisation, reward stages and control:
//!
//! - actions and states are 14 numbers: per arm (left, then right) 6 joint positions (rad) and
//!   the gripper normalised to [0 closed, 1 open]; actions are absolute position targets of the
//!   models' position actuators (the fingers get +g and -g of the unnormalised gripper);
//! - physics at the models' time step (MuJoCo's default 2 ms), control at 50 Hz (10 steps);
//! - reward stages 0-4 from contacts ([`reward`]); success is stage 4;
//! - the episode starts at gym-aloha's `START_ARM_POSE` with the objects where its
//!   `sample_box_pose` / `sample_insertion_pose` put them for the seed (numpy's generator,
//!   reproduced bit for bit in [`numpy_random`]);
//! - its cameras, plus a stereo pair centred on `top` ([`cameras`]), rendered with
//!   [`crate::render::Cameras`] (view `top`: `top_left`, `top_right`).

pub mod assets;
pub mod cameras;
pub mod expert;
pub mod ik;
pub mod numpy_random;
pub mod pose;
pub mod record;
pub mod reward;

use std::sync::Arc;

use mujoco_rs::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{Data, SimError};
use numpy_random::RandomState;
use reward::RewardGeoms;

/// Numbers of an action or a state.
pub const ACTION_DIM: usize = 14;
/// Control period (s): 50 Hz.
pub const CONTROL_DT: f64 = 0.02;
/// Steps of an episode (8 s): LeRobot evaluates gym-aloha with `episode_length = 400`, and
/// ACT's scripted demonstrations are that long (gym-aloha's own registration says 300, which
/// would cut demonstrations whose handover completes after step 300).
pub const MAX_STEPS: usize = 400;
pub const MAX_REWARD: u8 = 4;

/// The `robot_type` of ALOHA datasets (LeRobot's).
pub const ROBOT_TYPE: &str = "aloha";

/// The point-cloud crop of ALOHA scenes (world frame, m): above gym-aloha's table top (z = 0,
/// the table centred at y = 0.6), across both arms' reach (their bases at x = +-0.47, y = 0.5);
/// the objects start within x [-0.2, 0.2], y [0.4, 0.6].
pub const WORKSPACE: sp_data::point_cloud::Bounds = sp_data::point_cloud::Bounds {
    min: [-0.5, 0.1, 0.005],
    max: [0.5, 1.0, 0.5],
};

/// Joint positions of both arms at the start of an episode (gym-aloha's `START_ARM_POSE`): per
/// arm 6 joints, then the two fingers.
pub const START_ARM_POSE: [f64; 16] = [
    0.0, -0.96, 1.16, 0.0, -0.3, 0.0, 0.02239, -0.02239, 0.0, -0.96, 1.16, 0.0, -0.3, 0.0, 0.02239, -0.02239,
];
/// The left finger's joint position (m) at a fully open and a closed gripper.
pub const PUPPET_GRIPPER_POSITION_OPEN: f64 = 0.058;
pub const PUPPET_GRIPPER_POSITION_CLOSE: f64 = 0.01844;

/// Finger position (m) -> [0 closed, 1 open].
pub fn normalize_gripper_position(x: f64) -> f64 {
    (x - PUPPET_GRIPPER_POSITION_CLOSE) / (PUPPET_GRIPPER_POSITION_OPEN - PUPPET_GRIPPER_POSITION_CLOSE)
}

/// [0 closed, 1 open] -> finger position (m).
pub fn unnormalize_gripper_position(g: f64) -> f64 {
    g * (PUPPET_GRIPPER_POSITION_OPEN - PUPPET_GRIPPER_POSITION_CLOSE) + PUPPET_GRIPPER_POSITION_CLOSE
}

/// `seed` as gym-aloha's numpy seed (at most 2^32 - 1).
pub fn gym_seed(seed: u64) -> Result<u32, SimError> {
    u32::try_from(seed).map_err(|_| SimError::BadAction {
        name: "seed".into(),
        reason: format!("{seed} is above gym-aloha's 2^32 - 1"),
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AlohaTask {
    TransferCube,
    Insertion,
}

impl AlohaTask {
    /// gym-aloha's reward stages 1-4 by name (an episode's stage is its highest reward).
    pub fn stages(self) -> &'static [&'static str] {
        match self {
            Self::TransferCube => &["touched", "lifted", "handover attempted", "transferred"],
            Self::Insertion => &["touched both", "grasped both", "peg touches socket", "inserted"],
        }
    }

    pub const ALL: [Self; 2] = [Self::TransferCube, Self::Insertion];

    pub fn name(self) -> &'static str {
        match self {
            Self::TransferCube => "aloha-transfer-cube",
            Self::Insertion => "aloha-insertion",
        }
    }

    /// The joint-controlled model (the end-effector variants drive mocap bodies instead).
    fn model_file(self) -> &'static str {
        match self {
            Self::TransferCube => "bimanual_viperx_transfer_cube.xml",
            Self::Insertion => "bimanual_viperx_insertion.xml",
        }
    }

    /// Positions (x, y, z) of the free objects for `seed`, in qpos order: the cube; or the peg,
    /// then the socket. gym-aloha's `sample_box_pose` / `sample_insertion_pose`.
    pub fn initial_objects(self, seed: u32) -> Vec<[f64; 3]> {
        let mut rng = RandomState::new(seed);
        match self {
            Self::TransferCube => vec![rng.uniform([[0.0, 0.2], [0.4, 0.6], [0.05, 0.05]])],
            Self::Insertion => vec![
                rng.uniform([[0.1, 0.2], [0.4, 0.6], [0.05, 0.05]]),
                rng.uniform([[-0.2, -0.1], [0.4, 0.6], [0.05, 0.05]]),
            ],
        }
    }
}

/// What a step gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlohaStep {
    pub reward: u8,
    pub success: bool,
    /// Success, or the step limit reached.
    pub done: bool,
}

/// One ALOHA episode: the model, its state, the reward geoms.
pub struct AlohaEnv {
    task: AlohaTask,
    data: Data,
    rewards: RewardGeoms,
    physics_per_step: usize,
    steps: usize,
}

impl std::fmt::Debug for AlohaEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AlohaEnv")
            .field("task", &self.task)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl AlohaEnv {
    /// `task`'s model from gym-aloha's assets with the default stereo pair on `top`, at the
    /// start of episode `seed`.
    pub fn new(task: AlohaTask, seed: u32) -> Result<Self, SimError> {
        Self::with_baseline(task, seed, cameras::TOP_STEREO_BASELINE_M)
    }

    /// As [`AlohaEnv::new`], the stereo pair `baseline_m` wide.
    pub fn with_baseline(task: AlohaTask, seed: u32, baseline_m: f64) -> Result<Self, SimError> {
        let path = assets::assets_dir()?.join(task.model_file());
        let model = Arc::new(cameras::model_with_stereo(&path, baseline_m)?);
        let physics_per_step = (CONTROL_DT / model.opt().timestep).round().max(1.0) as usize;
        let rewards = RewardGeoms::find(&model, task)?;
        let mut env = Self {
            task,
            data: MjData::new(model),
            rewards,
            physics_per_step,
            steps: 0,
        };
        env.reset(seed);
        Ok(env)
    }

    /// Back to the start of episode `seed` (as gym-aloha's `reset(seed=seed)`).
    pub fn reset(&mut self, seed: u32) {
        self.data.reset();
        let objects = self.task.initial_objects(seed);
        let qpos = self.data.qpos_mut();
        qpos[..16].copy_from_slice(&START_ARM_POSE);
        // each object's free joint: position, then the identity quaternion (w first)
        for (i, position) in objects.iter().enumerate() {
            let at = 16 + 7 * i;
            qpos[at..at + 3].copy_from_slice(position);
            qpos[at + 3..at + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        }
        self.data.ctrl_mut()[..16].copy_from_slice(&START_ARM_POSE);
        self.data.forward();
        self.steps = 0;
    }

    pub fn task(&self) -> AlohaTask {
        self.task
    }

    pub fn data(&self) -> &Data {
        &self.data
    }

    pub fn data_mut(&mut self) -> &mut Data {
        &mut self.data
    }

    /// Physics steps per control step.
    pub fn physics_per_step(&self) -> usize {
        self.physics_per_step
    }

    /// Joint positions, grippers normalised: the 14-D state (`observation.state`).
    pub fn qpos(&self) -> [f32; ACTION_DIM] {
        let q = self.data.qpos();
        self.per_arm(|arm| {
            let j = 8 * arm;
            let mut out = [0.0; 7];
            out[..6].copy_from_slice(&q[j..j + 6]);
            out[6] = normalize_gripper_position(q[j + 6]);
            out
        })
    }

    /// Joint velocities, grippers normalised by the finger's range.
    pub fn qvel(&self) -> [f32; ACTION_DIM] {
        let v = self.data.qvel();
        self.per_arm(|arm| {
            let j = 8 * arm;
            let mut out = [0.0; 7];
            out[..6].copy_from_slice(&v[j..j + 6]);
            out[6] = v[j + 6] / (PUPPET_GRIPPER_POSITION_OPEN - PUPPET_GRIPPER_POSITION_CLOSE);
            out
        })
    }

    fn per_arm(&self, arm: impl Fn(usize) -> [f64; 7]) -> [f32; ACTION_DIM] {
        let (left, right) = (arm(0), arm(1));
        std::array::from_fn(|i| if i < 7 { left[i] } else { right[i - 7] } as f32)
    }

    /// The reward stage of the current state.
    pub fn reward(&self) -> u8 {
        self.rewards.stage(&self.data)
    }

    /// Holds `action` (14 numbers, see the module doc) for one control period.
    pub fn step(&mut self, action: &[f32]) -> Result<AlohaStep, SimError> {
        if action.len() != ACTION_DIM {
            return Err(SimError::BadAction {
                name: "action".into(),
                reason: format!(
                    "has {} numbers, expected {ACTION_DIM} (per arm 6 joints and the gripper)",
                    action.len()
                ),
            });
        }
        if let Some(i) = action.iter().position(|v| !v.is_finite()) {
            return Err(SimError::BadAction {
                name: format!("action[{i}]"),
                reason: format!("is {}", action[i]),
            });
        }
        let ctrl = self.data.ctrl_mut();
        for arm in 0..2 {
            let (a, c) = (7 * arm, 8 * arm);
            for j in 0..6 {
                ctrl[c + j] = f64::from(action[a + j]);
            }
            let finger = unnormalize_gripper_position(f64::from(action[a + 6]));
            ctrl[c + 6] = finger;
            ctrl[c + 7] = -finger;
        }
        for _ in 0..self.physics_per_step {
            self.data.step();
        }
        // mj_step leaves the contacts of the state before its last integration; dm_control's
        // step ends with mj_step1, so gym-aloha's reward reads the new state's contacts.
        self.data.forward();
        self.steps += 1;
        let reward = self.reward();
        let success = reward == MAX_REWARD;
        Ok(AlohaStep {
            reward,
            success,
            done: success || self.steps >= MAX_STEPS,
        })
    }
}
