//! `insert`: pick up a flat tile standing on the table and insert it upright into a slot (the
//! paper's Toast Insert).
//!
//! The tile's size grows with its distance from the external camera, so that its apparent size
//! in one image does not tell how far away it is; the slot's position is random too, and its
//! clearance (5 mm a side, along world x, roughly the viewing direction of the `frontview` rigs) asks for the
//! slot's position to about that. The gripper is turned 90 degrees so that its fingers close
//! across the tile's thin side (world x). The scripted expert reads the tile and the slot from the
//! simulator: above the tile, down, settle, close, lift, over the slot (correcting for where the
//! tile sits in the grasp), down until the tile's bottom is 1 cm above the table (1.5 cm inside
//! the walls), open. Success: the tile stands upright in the slot with its bottom below half the
//! wall height, and the gripper has let go.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::pick_script::{CARRY_Z, PICK_STAGES, PickPhase, PickScript, PickTargets, pick_stage};
use super::{Layout, Task, body_position, pick_start, walls};
use crate::pose::{MAX_OPENING, Mat3, Pose};
use crate::vec3::{Vec3, norm, sub};
use crate::{Data, SimError, StereoPair};

/// Clearance between the tile and each long wall of the slot (metres).
const CLEARANCE: f64 = 0.005;
/// Height of the slot's walls.
const WALL_HEIGHT: f64 = 0.025;
/// Wall thickness.
const WALL: f64 = 0.008;
/// The fingertips hold the tile this far above its centre (a grasp over its upper half).
const GRASP_ABOVE_CENTRE: f64 = 0.005;
/// The gripper turned 90 degrees about z, so that its fingers close along world x: carrying the
/// tile along y then pushes it across the fingers' faces (held by friction) rather than along
/// the closing axis (held only by the finger servos, which yield).
pub(super) const YAW_90: Mat3 = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
/// Fingertips sit this far below the gripper's origin.
const FINGERTIP: f64 = 0.005;

/// The expert settles 2 steps around the tile before closing; arrivals within 3 mm.
const SCRIPT: PickScript = PickScript {
    settle_steps: 2,
    tolerance: 0.003,
    speed: 0.04,
    grasp_opening: MAX_OPENING,
    release_opening: MAX_OPENING,
};

#[derive(Debug, Clone)]
pub struct Insert {
    /// Tile half-width / distance to the camera.
    pub angular_size: f64,
    /// Tile half-sizes (x: thickness, y: width, z: height).
    half: Vec3,
    slot: Vec3,
    /// Tile position minus gripper position, measured while lifting.
    offset: Vec3,
    phase: PickPhase,
}

impl Default for Insert {
    fn default() -> Self {
        Self {
            angular_size: 0.035,
            half: [0.008, 0.03, 0.03],
            slot: [0.0; 3],
            offset: [0.0; 3],
            phase: PickPhase::Above,
        }
    }
}

impl Insert {
    /// Whether the tile centred at `tile` is over the slot's opening.
    fn over_slot(&self, tile: Vec3) -> bool {
        let [ix, iy] = self.slot_inner();
        (tile[0] - self.slot[0]).abs() < ix && (tile[1] - self.slot[1]).abs() < iy
    }

    /// Inner half-sizes of the slot (x: across, with the clearance; y: along).
    fn slot_inner(&self) -> [f64; 2] {
        [self.half[0] + CLEARANCE, self.half[1] + 0.012]
    }
}

impl Task for Insert {
    fn object_material(&self) -> &'static str {
        "tile"
    }

    fn instruction(&self) -> &'static str {
        "insert the tile into the slot"
    }

    fn max_steps(&self) -> usize {
        100
    }

    fn sample(&mut self, rng: &mut ChaCha8Rng, rig: &StereoPair) -> Result<Layout, SimError> {
        self.phase = PickPhase::Above;
        let camera = rig.left.position;
        for _ in 0..1000 {
            let tile = [rng.random_range(-0.12..0.12), rng.random_range(-0.22..-0.04), 0.0];
            let slot = [rng.random_range(-0.12..0.12), rng.random_range(0.06..0.22), 0.0];
            if norm(sub(tile, slot)) < 0.16 {
                continue;
            }
            let width = (self.angular_size * norm(sub(tile, camera))).clamp(0.022, 0.04);
            self.half = [0.008, width, width];
            self.slot = slot;
            let [hx, hy, hz] = self.half;
            let (tx, ty) = (tile[0], tile[1]);
            let (sx, sy) = (slot[0], slot[1]);
            let objects = format!(
                r#"<body name="tile" pos="{tx} {ty} {hz}"><freejoint/><geom name="tile" type="box" size="{hx} {hy} {hz}" material="tile" density="300" friction="1.5 0.01 0.0001" condim="4"/></body>
  <body name="slot" pos="{sx} {sy} 0">
    {}
  </body>"#,
                walls("slot", self.slot_inner(), WALL, WALL_HEIGHT, "slot"),
            );
            return Ok(Layout {
                assets: r#"<texture name="tile" type="cube" builtin="checker" rgb1="0.85 0.55 0.2" rgb2="0.95 0.9 0.75" width="32" height="32"/>
  <material name="tile" texture="tile"/>
  <texture name="slot" type="2d" builtin="checker" rgb1="0.25 0.3 0.65" rgb2="0.15 0.18 0.45" width="64" height="64"/>
  <material name="slot" texture="slot" texrepeat="3 3"/>"#
                    .into(),
                objects,
                gripper_start: pick_start(rng, YAW_90),
            });
        }
        Err(SimError::Placement)
    }

    fn expert(&mut self, data: &Data, last: &Pose) -> Pose {
        let tile = body_position(data, "tile");
        if self.phase == PickPhase::Lift {
            // Where the tile sits in the grasp, for carrying it over the slot.
            self.offset = sub(tile, body_position(data, "gripper"));
        }
        let top = 2.0 * self.half[2];
        // Gripper origin height with the fingertips just above the tile's centre.
        let grasp_z = self.half[2] + GRASP_ABOVE_CENTRE + FINGERTIP;
        let over_slot = |z: f64| [self.slot[0] - self.offset[0], self.slot[1] - self.offset[1], z];
        let targets = PickTargets {
            above: [tile[0], tile[1], top + 0.08],
            grasp: [tile[0], tile[1], grasp_z],
            over_goal: over_slot(CARRY_Z),
            // The tile's bottom a centimetre above the table, inside the slot.
            release: over_slot(self.half[2] + 0.01 - self.offset[2]),
        };
        SCRIPT.step(&mut self.phase, &targets, last)
    }

    fn stages(&self) -> &'static [&'static str] {
        PICK_STAGES
    }

    /// Over the goal: the tile's centre over the slot's opening.
    fn stage(&self, data: &Data) -> usize {
        let tile = body_position(data, "tile");
        pick_stage(tile[2], self.half[2], self.over_slot(tile), self.success(data))
    }

    fn success(&self, data: &Data) -> bool {
        let tile = body_position(data, "tile");
        let inside = self.over_slot(tile);
        let seated = tile[2] - self.half[2] < WALL_HEIGHT / 2.0;
        let upright = super::body_up(data, "tile") > 0.85;
        let released = super::gripper_opening(data) > 2.0 * self.half[0] + 0.01;
        inside && seated && upright && released
    }
}
