//! Tasks: a randomised layout from a seed, a scripted expert with privileged state, a success
//! test, a step limit. Object size and distance vary together so that apparent size in one image
//! does not settle depth.

mod hang;
mod insert;
mod pick_place;
mod pick_place_depth;
mod pick_script;
mod reach;

use mujoco_rs::prelude::*;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use hang::Hang;
pub use insert::Insert;
pub use pick_place::PickPlace;
pub use pick_place_depth::PickPlaceDepth;
pub use reach::Reach;

use crate::pose::Pose;
use crate::rig::StereoPair;
use crate::vec3::Vec3;
use crate::{Data, SimError};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TaskKind {
    /// Touch a floating target whose depth along the left camera's ray is random and whose
    /// radius grows with it (the smallest depth-ambiguous task).
    Reach,
    /// Pick a block (size proportional to its distance from the camera) and put it in a bin.
    PickPlace,
    /// `pick-place` with the block on an invisible support, on the left camera's ray at a
    /// random depth and sized with it (depth-ambiguous in one image, as `reach`).
    PickPlaceDepth,
    /// Pick a standing tile (size proportional to its distance) and insert it into a slot with
    /// 5 mm clearance.
    Insert,
    /// Pick a ring off the table by its rim and hang it on a peg (both sized with their
    /// distance); the peg must be located to about 2 cm.
    Hang,
    /// `hang` with the peg on an invisible support, its top on the left camera's ray at a
    /// random depth and sized with it (depth-ambiguous in one image, as `reach`).
    HangDepth,
}

impl TaskKind {
    pub fn build(self) -> Box<dyn Task> {
        match self {
            Self::Reach => Box::new(Reach::default()),
            Self::PickPlace => Box::new(PickPlace::default()),
            Self::PickPlaceDepth => Box::new(PickPlaceDepth::default()),
            Self::Insert => Box::new(Insert::default()),
            Self::Hang => Box::new(Hang::default()),
            Self::HangDepth => Box::new(Hang::depth_ambiguous()),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Reach => "reach",
            Self::PickPlace => "pick-place",
            Self::PickPlaceDepth => "pick-place-depth",
            Self::Insert => "insert",
            Self::Hang => "hang",
            Self::HangDepth => "hang-depth",
        }
    }
}

impl std::fmt::Display for TaskKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The objects a task adds to the scene, and where the gripper starts.
#[derive(Debug, Clone)]
pub struct Layout {
    pub assets: String,
    pub objects: String,
    pub gripper_start: Pose,
}

pub trait Task: Send {
    /// The language instruction stored with each episode.
    fn instruction(&self) -> &'static str;
    /// The MJCF material of the object the task manipulates (what `--object-material`
    /// replaces).
    fn object_material(&self) -> &'static str;
    /// Control steps before an episode counts as failed.
    fn max_steps(&self) -> usize;
    /// A new random layout (objects, sizes, start pose) seen through `rig`.
    fn sample(&mut self, rng: &mut ChaCha8Rng, rig: &StereoPair) -> Result<Layout, SimError>;
    /// The expert's next absolute end-effector command, given the last command.
    fn expert(&mut self, data: &Data, last_command: &Pose) -> Pose;
    fn success(&self, data: &Data) -> bool;

    /// The stages an episode passes on the way to success, in order, the last being success
    /// itself (failure modes are told apart by the last stage reached).
    fn stages(&self) -> &'static [&'static str] {
        &["success"]
    }

    /// How many of [`Task::stages`] the state in `data` shows reached (0 ..= `stages().len()`).
    fn stage(&self, data: &Data) -> usize {
        usize::from(self.success(data))
    }

    /// Where a plan made before any feedback aims (`aim`: the gripper position that ends the
    /// action chunk sampled from the episode's first observation), measured in the task's own
    /// terms, by name. Empty (the default) for tasks judged by success alone.
    fn aim_metrics(&self, _rig: &StereoPair, _aim: Vec3) -> AimMetrics {
        AimMetrics::new()
    }

    /// What [`Task::aim_metrics`] measure, in a sentence for reports; None when it measures
    /// nothing.
    fn aim_metrics_doc(&self) -> Option<&'static str> {
        None
    }
}

/// A task's measures of an aim point, by name.
pub type AimMetrics = std::collections::BTreeMap<&'static str, f64>;

/// Id of a model object the scene is known to define (bodies and joints of the gripper and of
/// the task's objects).
fn scene_id(data: &Data, kind: MjtObjBase, name: &str) -> usize {
    data.model()
        .name_to_id(kind, name)
        .unwrap_or_else(|| unreachable!("the scene defines {kind:?} `{name}`"))
}

/// World position of a body.
pub fn body_position(data: &Data, name: &str) -> Vec3 {
    data.xpos()[scene_id(data, MjtObjBase::mjOBJ_BODY, name)]
}

/// Radius of a sphere (or the first size of any geom).
pub fn geom_radius(data: &Data, name: &str) -> f64 {
    data.model().geom_size()[scene_id(data, MjtObjBase::mjOBJ_GEOM, name)][0]
}

/// Cosine between a body's z axis and the world's: 1 when upright.
pub fn body_up(data: &Data, name: &str) -> f64 {
    data.xmat()[scene_id(data, MjtObjBase::mjOBJ_BODY, name)][8]
}

/// Position of a one-dof joint (slide: metres).
pub fn joint_position(data: &Data, name: &str) -> f64 {
    let j = scene_id(data, MjtObjBase::mjOBJ_JOINT, name);
    data.qpos()[data.model().jnt_qposadr()[j] as usize]
}

/// Linear speed of the gripper (metres per second), from its free joint.
pub fn gripper_speed(data: &Data) -> f64 {
    let j = scene_id(data, MjtObjBase::mjOBJ_JOINT, "gripper_free");
    let at = data.model().jnt_dofadr()[j] as usize;
    crate::vec3::norm([data.qvel()[at], data.qvel()[at + 1], data.qvel()[at + 2]])
}

/// Distance between the fingers (metres).
pub fn gripper_opening(data: &Data) -> f64 {
    joint_position(data, "finger_left") + joint_position(data, "finger_right")
}

/// Four box walls (geoms named `<name>_n/s/e/w`) standing on z = 0 around an inner rectangle
/// of half-sizes `inner` (x, y) centred on the body's origin: a bin or a slot.
pub fn walls(name: &str, inner: [f64; 2], thickness: f64, height: f64, material: &str) -> String {
    let [ix, iy] = inner;
    let (t, h) = (thickness, height / 2.0);
    [
        ("n", 0.0, iy + t, ix + 2.0 * t, t),
        ("s", 0.0, -(iy + t), ix + 2.0 * t, t),
        ("e", ix + t, 0.0, t, iy),
        ("w", -(ix + t), 0.0, t, iy),
    ]
    .iter()
    .map(|(side, x, y, sx, sy)| {
        format!(r#"<geom name="{name}_{side}" type="box" pos="{x} {y} {h}" size="{sx} {sy} {h}" material="{material}"/>"#)
    })
    .collect()
}

/// Where the gripper starts, before jitter: above the robot's side of the table.
pub const HOME: Vec3 = [-0.2, 0.0, 0.25];

/// Where the pick tasks start the open gripper: HOME jittered by up to 3 cm in x and y.
pub fn pick_start(rng: &mut ChaCha8Rng, rotation: crate::pose::Mat3) -> Pose {
    use rand::Rng;
    Pose {
        position: [
            HOME[0] + rng.random_range(-0.03..0.03),
            HOME[1] + rng.random_range(-0.03..0.03),
            HOME[2],
        ],
        rotation,
        gripper: crate::pose::MAX_OPENING,
    }
}

/// Moves `from` toward `to` by at most `max_step` metres.
pub fn step_toward(from: Vec3, to: Vec3, max_step: f64) -> Vec3 {
    let d = crate::vec3::sub(to, from);
    let n = crate::vec3::norm(d);
    if n <= max_step {
        to
    } else {
        crate::vec3::add(from, crate::vec3::scale(d, max_step / n))
    }
}
