//! One episode of a task: reset from a seed (a fresh model of the sampled layout), step with an
//! absolute end-effector action at the control rate, observe the stereo views and the proprio.

use std::sync::Arc;

use mujoco_rs::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::depth_sensor::DepthModel;
use crate::material::ObjectMaterial;
use crate::pose::{MAX_OPENING, POSE_DIM, Pose, matrix_from_xmat};
use crate::render::{Cameras, StereoFrame};
use crate::rig::{RigConfig, StereoPair};
use crate::scene::{EXTERNAL_VIEW, SceneSpec, WRIST_VIEW, scene_xml};
use crate::tasks::{Task, TaskKind};
use crate::{Data, SimError};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvConfig {
    pub task: TaskKind,
    pub rig: RigConfig,
    /// Add the wrist stereo camera (2 cm baseline) as a second view.
    pub wrist: bool,
    /// Render the left camera's depth too.
    pub depth: bool,
    /// The depth the observations carry: as rendered, or as a depth sensor reads it.
    #[serde(default)]
    pub depth_model: DepthModel,
    /// What the manipulated object is made of (glass and steel defeat depth sensors).
    #[serde(default)]
    pub object_material: ObjectMaterial,
    /// Control steps per second (actions are held for 1 / control_hz).
    pub control_hz: f64,
}

impl EnvConfig {
    pub fn new(task: TaskKind) -> Self {
        Self {
            task,
            rig: RigConfig::default(),
            wrist: false,
            depth: false,
            depth_model: DepthModel::Perfect,
            object_material: ObjectMaterial::Default,
            control_hz: 10.0,
        }
    }

    /// View names in observation order: `front`, then `wrist` when enabled.
    pub fn views(&self) -> Vec<&'static str> {
        let mut views = vec![EXTERNAL_VIEW];
        if self.wrist {
            views.push(WRIST_VIEW);
        }
        views
    }
}

/// The cameras' images and the proprio at one control step.
#[derive(Debug, Clone)]
pub struct Observation {
    /// One stereo frame per view of [`EnvConfig::views`].
    pub frames: Vec<StereoFrame>,
    /// End-effector pose and gripper opening, [`crate::pose`] layout.
    pub state: [f32; POSE_DIM],
}

#[derive(Debug, Clone)]
pub struct StepOutcome {
    pub observation: Observation,
    pub success: bool,
    /// How many of the task's stages ([`Env::stages`]) the state after the step shows reached.
    pub stage: usize,
    /// Success, or the task's step limit reached.
    pub done: bool,
}

pub struct Env {
    config: EnvConfig,
    rig: StereoPair,
    task: Box<dyn Task>,
    data: Data,
    cameras: Cameras,
    command: Pose,
    steps: usize,
    physics_per_step: usize,
    /// The depth sensor's noise, its own stream of the episode's seed.
    sensor_rng: ChaCha8Rng,
}

impl std::fmt::Debug for Env {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Env")
            .field("config", &self.config)
            .field("steps", &self.steps)
            .finish()
    }
}

/// Mixed into the episode seed for the depth sensor's stream (its noise does not shift the
/// layout's random draws).
const SENSOR_STREAM: u64 = 0x5e45_0d3e_9a11_7c01;

/// Physics steps the gripper gets to settle on its start pose before the first observation.
const SETTLE_STEPS: usize = 100;

impl Env {
    /// A new episode: the task's layout for `seed`, compiled, settled.
    pub fn new(config: &EnvConfig, seed: u64) -> Result<Self, SimError> {
        Self::build(config, seed, None)
    }

    /// The episode on `seed`, keeping the renderer of `previous` when given (creating an EGL
    /// context costs more than compiling a scene). Loops over many seeds call this.
    pub fn next(previous: Option<Self>, config: &EnvConfig, seed: u64) -> Result<Self, SimError> {
        Self::build(config, seed, previous.map(|e| e.cameras))
    }

    fn build(config: &EnvConfig, seed: u64, cameras: Option<Cameras>) -> Result<Self, SimError> {
        let rig = StereoPair::external(&config.rig);
        let mut task = config.task.build();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let layout = task.sample(&mut rng, &rig)?;
        let xml = scene_xml(&SceneSpec {
            external: rig,
            wrist: config.wrist,
            assets: config
                .object_material
                .restyle(&layout.assets, task.object_material()),
            objects: layout.objects,
            gripper_start: layout.gripper_start,
        });
        let model = Arc::new(MjModel::from_xml_string(&xml).map_err(|e| SimError::Model(e.to_string()))?);
        let physics_per_step = (1.0 / (config.control_hz * model.opt().timestep))
            .round()
            .max(1.0) as usize;
        let cameras = match cameras {
            // Same scene structure, so the same camera ids; textures are the same assets.
            Some(c) if c.can_render() => c,
            _ => Cameras::new(&model, &config.views(), config.rig.image_size, config.depth)?,
        };
        let data = MjData::new(model);
        let mut env = Self {
            config: config.clone(),
            rig,
            task,
            data,
            cameras,
            command: layout.gripper_start,
            steps: 0,
            physics_per_step,
            sensor_rng: ChaCha8Rng::seed_from_u64(seed ^ SENSOR_STREAM),
        };
        env.apply(layout.gripper_start);
        for _ in 0..SETTLE_STEPS {
            env.data.step();
        }
        Ok(env)
    }

    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// The task's measures of an aim point in this episode ([`crate::tasks::Task::aim_metrics`]).
    pub fn aim_metrics(&self, aim: crate::vec3::Vec3) -> crate::tasks::AimMetrics {
        self.task.aim_metrics(&self.rig, aim)
    }

    pub fn rig(&self) -> &StereoPair {
        &self.rig
    }

    pub fn instruction(&self) -> &'static str {
        self.task.instruction()
    }

    pub fn max_steps(&self) -> usize {
        self.task.max_steps()
    }

    pub fn can_render(&self) -> bool {
        self.cameras.can_render()
    }

    pub fn data_mut(&mut self) -> &mut Data {
        &mut self.data
    }

    /// Sets the mocap target and the finger position targets.
    fn apply(&mut self, command: Pose) {
        let model = self.data.model();
        let body = model
            .name_to_id(MjtObjBase::mjOBJ_BODY, "gripper_target")
            .unwrap_or_else(|| unreachable!("the scene defines the gripper target"));
        let mocap = model.body_mocapid()[body] as usize;
        self.data.mocap_pos_mut()[mocap] = command.position;
        self.data.mocap_quat_mut()[mocap] = command.quaternion();
        let half = command.gripper.clamp(0.0, MAX_OPENING) / 2.0;
        self.data.ctrl_mut().copy_from_slice(&[half, half]);
    }

    /// The end-effector pose and opening now.
    pub fn state(&self) -> [f32; POSE_DIM] {
        let model = self.data.model();
        let body = model
            .name_to_id(MjtObjBase::mjOBJ_BODY, "gripper")
            .unwrap_or_else(|| unreachable!("the scene defines the gripper"));
        Pose {
            position: self.data.xpos()[body],
            rotation: matrix_from_xmat(&self.data.xmat()[body]),
            gripper: crate::tasks::gripper_opening(&self.data),
        }
        .to_vector()
    }

    /// Renders every view (fails with [`SimError::NoRenderer`] without EGL).
    pub fn observe(&mut self) -> Result<Observation, SimError> {
        let mut frames = self.cameras.render(&mut self.data)?;
        if self.config.depth_model != DepthModel::Perfect {
            let holes = self.config.object_material.defeats_depth_sensors();
            for (view, frame) in self.config.views().into_iter().zip(&mut frames) {
                let Some(depth) = &frame.depth else { continue };
                let mut read = self
                    .config
                    .depth_model
                    .apply(depth, frame.left.width, &mut self.sensor_rng);
                if holes {
                    for pixel in self.object_pixels(view)? {
                        read[pixel] = 0.0;
                    }
                }
                frame.depth = Some(read);
            }
        }
        Ok(Observation {
            frames,
            state: self.state(),
        })
    }

    /// The pixels of `view`'s left camera whose ray first hits the manipulated object.
    fn object_pixels(&mut self, view: &str) -> Result<Vec<usize>, SimError> {
        let model = self.data.model();
        let Some(material) = model.name_to_id(MjtObjBase::mjOBJ_MATERIAL, self.task.object_material()) else {
            return Ok(Vec::new());
        };
        let matids: Vec<i32> = model.geom_matid().to_vec();
        let left = crate::point_cloud::camera_pose(&self.data, &format!("{view}_left"))?;
        let pair = StereoPair {
            left,
            right: left,
            ..self.rig
        };
        let (_, geoms) = crate::render::ray_depth_and_segmentation(&mut self.data, &pair);
        Ok(geoms
            .iter()
            .enumerate()
            .filter(|(_, g)| **g >= 0 && matids[**g as usize] == material as i32)
            .map(|(i, _)| i)
            .collect())
    }

    /// The stages an episode of the task passes on the way to success, the last being success.
    pub fn stages(&self) -> &'static [&'static str] {
        self.task.stages()
    }

    /// The scripted expert's next action.
    pub fn expert_action(&mut self) -> [f32; POSE_DIM] {
        self.task.expert(&self.data, &self.command).to_vector()
    }

    /// Holds `action` (the [`crate::pose`] layout) for one control period.
    pub fn step(&mut self, action: &[f32]) -> Result<StepOutcome, SimError> {
        if action.len() != POSE_DIM {
            return Err(SimError::BadAction {
                name: "action".into(),
                reason: format!("has {} numbers, expected {POSE_DIM}", action.len()),
            });
        }
        if let Some(i) = action.iter().position(|v| !v.is_finite()) {
            return Err(SimError::BadAction {
                name: format!("action[{i}]"),
                reason: format!("is {}", action[i]),
            });
        }
        self.command = Pose::from_vector(action);
        self.apply(self.command);
        for _ in 0..self.physics_per_step {
            self.data.step();
        }
        self.steps += 1;
        let success = self.task.success(&self.data);
        let stage = self.task.stage(&self.data);
        let observation = self.observe()?;
        Ok(StepOutcome {
            observation,
            success,
            stage,
            done: success || self.steps >= self.task.max_steps(),
        })
    }
}
