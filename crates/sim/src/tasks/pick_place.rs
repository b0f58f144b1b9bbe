//! `pick-place`: pick a block off the table and put it into a bin (the paper's Banana PnP).
//!
//! The block's size grows with its distance from the external camera, so that its apparent size
//! in one image does not tell how far away it is; the bin's position is random too. The scripted
//! expert reads both positions from the simulator: above the block, down, close, lift, over the
//! bin, down, open. Success: the block rests inside the bin and the gripper has let go.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::pick_script::{CARRY_Z, PICK_STAGES, PickPhase, PickScript, PickTargets, pick_stage};
use super::{Layout, Task, body_position, pick_start, walls};
use crate::pose::{IDENTITY, MAX_OPENING, Pose};
use crate::vec3::{Vec3, norm, sub};
use crate::{Data, SimError, StereoPair};

/// Inner half-width of the bin and the height of its walls (metres).
const BIN_HALF: f64 = 0.065;
const BIN_WALL: f64 = 0.045;
/// The expert closes on arrival at the block, within 5 mm.
pub(super) const SCRIPT: PickScript = PickScript {
    settle_steps: 0,
    tolerance: 0.005,
    speed: 0.04,
    grasp_opening: MAX_OPENING,
    release_opening: MAX_OPENING,
};

#[derive(Debug, Clone)]
pub struct PickPlace {
    /// Block half-size / distance to the camera.
    pub angular_size: f64,
    half: f64,
    bin: Vec3,
    phase: PickPhase,
}

impl Default for PickPlace {
    fn default() -> Self {
        Self {
            angular_size: 0.025,
            half: 0.02,
            bin: [0.0; 3],
            phase: PickPhase::Above,
        }
    }
}

impl Task for PickPlace {
    fn object_material(&self) -> &'static str {
        BLOCK_MATERIAL
    }

    fn instruction(&self) -> &'static str {
        INSTRUCTION
    }

    fn max_steps(&self) -> usize {
        MAX_STEPS
    }

    fn sample(&mut self, rng: &mut ChaCha8Rng, rig: &StereoPair) -> Result<Layout, SimError> {
        self.phase = PickPhase::Above;
        let camera = rig.left.position;
        for _ in 0..1000 {
            let block = [rng.random_range(-0.12..0.12), rng.random_range(-0.22..-0.02), 0.0];
            let bin = [rng.random_range(-0.12..0.12), rng.random_range(0.08..0.22), 0.0];
            let half = (self.angular_size * norm(sub(block, camera))).clamp(0.012, 0.03);
            if norm(sub(block, bin)) < BIN_HALF + 0.08 {
                continue;
            }
            let block = [block[0], block[1], half];
            self.half = half;
            self.bin = bin;
            return Ok(Layout {
                assets: ASSETS.into(),
                objects: format!("{}\n  {}", block_xml(block, half), bin_xml(bin)),
                gripper_start: pick_start(rng, IDENTITY),
            });
        }
        Err(SimError::Placement)
    }

    fn expert(&mut self, data: &Data, last: &Pose) -> Pose {
        let block = body_position(data, "block");
        let targets = to_bin(block, self.half.max(0.015), self.bin);
        SCRIPT.step(&mut self.phase, &targets, last)
    }

    fn success(&self, data: &Data) -> bool {
        in_bin(data, self.bin, self.half)
    }

    fn stages(&self) -> &'static [&'static str] {
        PICK_STAGES
    }

    fn stage(&self, data: &Data) -> usize {
        bin_stage(data, self.bin, self.half, self.half)
    }
}

/// What the pick-place tasks share: the block's material, the instruction, the step limit.
pub(super) const BLOCK_MATERIAL: &str = "block";
pub(super) const INSTRUCTION: &str = "put the block into the bin";
pub(super) const MAX_STEPS: usize = 90;

/// The block's and the bin's textures.
pub(super) const ASSETS: &str = r#"<texture name="block" type="cube" builtin="checker" rgb1="0.9 0.8 0.1" rgb2="0.2 0.5 0.9" width="32" height="32"/>
  <material name="block" texture="block"/>
  <texture name="bin" type="2d" builtin="checker" rgb1="0.2 0.6 0.3" rgb2="0.1 0.4 0.2" width="64" height="64"/>
  <material name="bin" texture="bin" texrepeat="3 3"/>"#;

/// A free block of half-size `half` centred at `centre`.
pub(super) fn block_xml([x, y, z]: Vec3, half: f64) -> String {
    format!(
        r#"<body name="block" pos="{x} {y} {z}"><freejoint/><geom name="block" type="box" size="{half} {half} {half}" material="block" density="400" friction="1.5 0.01 0.0001" condim="4"/></body>"#
    )
}

/// The bin standing on the table at `bin`.
pub(super) fn bin_xml([cx, cy, _]: Vec3) -> String {
    let (w, t) = (BIN_HALF, 0.006);
    format!(
        r#"<body name="bin" pos="{cx} {cy} 0">
    <geom name="bin_floor" type="box" pos="0 0 0.003" size="{ws} {ws} 0.003" material="bin"/>
    {}
  </body>"#,
        walls("bin", [w, w], t, BIN_WALL, "bin"),
        ws = w + 2.0 * t,
    )
}

/// The pick script's targets for a block at `block` grasped at height `grasp_z`, put in `bin`.
pub(super) fn to_bin(block: Vec3, grasp_z: f64, bin: Vec3) -> PickTargets {
    PickTargets {
        above: [block[0], block[1], block[2] + 0.1],
        grasp: [block[0], block[1], grasp_z],
        over_goal: [bin[0], bin[1], CARRY_Z],
        release: [bin[0], bin[1], 0.09],
    }
}

/// The block (half-size `half`) rests inside the bin and the gripper has let go.
/// The pick-place stage of the block that rested with its centre at `rest_z` (see
/// [`PICK_STAGES`]): over the goal is over the bin's floor.
pub(super) fn bin_stage(data: &Data, bin: Vec3, half: f64, rest_z: f64) -> usize {
    let block = body_position(data, "block");
    let over = (block[0] - bin[0]).abs() < BIN_HALF && (block[1] - bin[1]).abs() < BIN_HALF;
    pick_stage(block[2], rest_z, over, in_bin(data, bin, half))
}

pub(super) fn in_bin(data: &Data, bin: Vec3, half: f64) -> bool {
    let block = body_position(data, "block");
    let inside = (block[0] - bin[0]).abs() < BIN_HALF && (block[1] - bin[1]).abs() < BIN_HALF;
    let resting = block[2] < BIN_WALL;
    // Let go: the fingers are wider apart than the block.
    let released = super::gripper_opening(data) > 2.0 * half + 0.01;
    inside && resting && released
}
