//! `hang`: pick up a ring lying on the table by its rim and hang it on a peg (the paper's Cup
//! Hang; robosuite's peg-and-ring assembly).
//!
//! The ring (16 capsules around a circle, light enough for the fingers' grip to hold it level)
//! and the peg are each sized with their distance from the external camera, so that apparent
//! size in one image does not tell how far away they are; the peg's position is random, and the
//! ring's hole leaves 2-3.5 cm around it, so the peg must be located in depth to about that.
//!
//! The scripted expert reads the ring and the peg from the simulator: above the rim point
//! nearest the robot, with the fingers turned to close along x; down, settle, close across the
//! tube, lift; over the peg (carried along y, across the closing axis, so the ring's inertia
//! pushes along the fingers' faces rather than against one finger's servo), correcting for where
//! the ring sits in the grasp; down until the ring is 3 cm below the peg's top; open. Success:
//! the peg passes through the ring, the ring has dropped to the lower half of the peg, and the
//! gripper has let go.

use std::f64::consts::PI;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::insert::YAW_90;
use super::{Layout, Task, body_position, pick_start, step_toward};
use crate::pose::Pose;
use crate::rig::{Vec3, norm, sub};
use crate::{Data, SimError, StereoPair};

/// Capsules that make up the ring.
const SEGMENTS: usize = 16;
/// Radius of the ring's tube (metres).
const TUBE: f64 = 0.006;
/// Height the gripper carries the ring at (its bottom then clears the tallest peg).
const CARRY_Z: f64 = 0.2;
/// The ring is released this far below the peg's top.
const RELEASE_BELOW_TOP: f64 = 0.03;
/// Fingertips sit this far below the gripper's origin.
const FINGERTIP: f64 = 0.005;
/// Finger opening while approaching the tube: the finger inside the ring stays clear of its far
/// side.
const GRASP_OPENING: f64 = 0.035;
/// Finger opening that lets the ring go: wide enough for the tube, narrow enough that the finger
/// inside the ring does not push against the peg.
const RELEASE_OPENING: f64 = 0.024;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Above,
    Descend,
    /// Open, at rest around the tube, so the fingers do not close while the hand still moves.
    Settle(usize),
    Close(usize),
    Lift,
    OverPeg,
    Lower,
    Open(usize),
    Done,
}

#[derive(Debug, Clone)]
pub struct Hang {
    /// Ring radius / distance to the camera.
    pub angular_size: f64,
    pub speed: f64,
    /// Ring radius (centre of the tube).
    radius: f64,
    /// Peg: base position, radius, height.
    peg: Vec3,
    peg_radius: f64,
    peg_height: f64,
    /// Ring centre minus gripper position, measured while lifting.
    offset: Vec3,
    phase: Phase,
}

impl Default for Hang {
    fn default() -> Self {
        Self {
            angular_size: 0.045,
            speed: 0.04,
            radius: 0.035,
            peg: [0.0; 3],
            peg_radius: 0.008,
            peg_height: 0.1,
            offset: [0.0; 3],
            phase: Phase::Above,
        }
    }
}

/// MJCF of a flat ring of `SEGMENTS` capsules whose chords join around a circle of `radius`.
fn ring_geoms(radius: f64) -> String {
    let at = |k: f64| {
        let a = 2.0 * PI * k / SEGMENTS as f64;
        (radius * a.cos(), radius * a.sin())
    };
    (0..SEGMENTS)
        .map(|i| {
            let (x0, y0) = at(i as f64 - 0.5);
            let (x1, y1) = at(i as f64 + 0.5);
            format!(
                r#"<geom type="capsule" fromto="{x0:.5} {y0:.5} 0 {x1:.5} {y1:.5} 0" size="{TUBE}" material="ring" density="150" friction="1.5 0.01 0.0001" condim="4"/>"#
            )
        })
        .collect()
}

impl Task for Hang {
    fn instruction(&self) -> &'static str {
        "hang the ring on the peg"
    }

    fn max_steps(&self) -> usize {
        100
    }

    fn sample(&mut self, rng: &mut ChaCha8Rng, rig: &StereoPair) -> Result<Layout, SimError> {
        self.phase = Phase::Above;
        let camera = rig.left.position;
        for _ in 0..1000 {
            let ring = [rng.random_range(-0.12..0.12), rng.random_range(-0.2..-0.06), 0.0];
            let peg = [rng.random_range(-0.12..0.12), rng.random_range(0.06..0.2), 0.0];
            if norm(sub(ring, peg)) < 0.17 {
                continue;
            }
            self.radius = (self.angular_size * norm(sub(ring, camera))).clamp(0.033, 0.045);
            let peg_distance = norm(sub(peg, camera));
            self.peg = peg;
            self.peg_radius = (0.008 * peg_distance).clamp(0.0045, 0.007);
            self.peg_height = (0.11 * peg_distance).clamp(0.07, 0.12);
            let (rx, ry) = (ring[0], ring[1]);
            let (px, py) = (peg[0], peg[1]);
            let (pr, ph) = (self.peg_radius, self.peg_height / 2.0);
            let objects = format!(
                r#"<body name="ring" pos="{rx} {ry} {TUBE}"><freejoint/>{}</body>
  <body name="peg" pos="{px} {py} 0">
    <geom name="peg_base" type="cylinder" pos="0 0 0.002" size="{base} 0.002" material="peg"/>
    <geom name="peg" type="cylinder" pos="0 0 {ph}" size="{pr} {ph}" material="peg"/>
  </body>"#,
                ring_geoms(self.radius),
                base = 2.5 * pr,
            );
            return Ok(Layout {
                assets: r#"<texture name="ring" type="cube" builtin="checker" rgb1="0.85 0.2 0.25" rgb2="0.95 0.85 0.85" width="32" height="32"/>
  <material name="ring" texture="ring"/>
  <texture name="peg" type="cube" builtin="checker" rgb1="0.2 0.45 0.8" rgb2="0.85 0.9 0.95" width="32" height="32"/>
  <material name="peg" texture="peg" texrepeat="2 6"/>"#
                    .into(),
                objects,
                gripper_start: pick_start(rng, YAW_90),
            });
        }
        Err(SimError::Placement)
    }

    fn expert(&mut self, data: &Data, last: &Pose) -> Pose {
        let ring = body_position(data, "ring");
        // The rim's point nearest the robot (-x): a capsule's middle, whose tube runs along y
        // there, so the fingers (turned to close along x) close across it.
        let rim = [
            ring[0] - self.radius * (PI / SEGMENTS as f64).cos(),
            ring[1],
            TUBE,
        ];
        // Gripper origin height with the fingertips 2 mm above the table.
        let grasp_z = FINGERTIP + 0.002;
        let over_peg = |z: f64| [self.peg[0] - self.offset[0], self.peg[1] - self.offset[1], z];
        let mut command = *last;
        let target = match self.phase {
            Phase::Above => [rim[0], rim[1], 0.08],
            Phase::Descend | Phase::Settle(_) | Phase::Close(_) => [rim[0], rim[1], grasp_z],
            Phase::Lift => [last.position[0], last.position[1], CARRY_Z],
            Phase::OverPeg => over_peg(CARRY_Z),
            Phase::Lower | Phase::Open(_) | Phase::Done => {
                over_peg(self.peg_height - RELEASE_BELOW_TOP - self.offset[2])
            }
        };
        command.position = step_toward(last.position, target, self.speed);
        let arrived = norm(sub(command.position, target)) < 0.003;
        self.phase = match self.phase {
            Phase::Above if arrived => Phase::Descend,
            Phase::Descend if arrived => Phase::Settle(0),
            Phase::Settle(n) if n >= 1 => Phase::Close(0),
            Phase::Settle(n) => Phase::Settle(n + 1),
            Phase::Close(n) if n >= 4 => Phase::Lift,
            Phase::Close(n) => Phase::Close(n + 1),
            Phase::Lift => {
                self.offset = sub(ring, body_position(data, "gripper"));
                if arrived { Phase::OverPeg } else { Phase::Lift }
            }
            Phase::OverPeg if arrived => Phase::Lower,
            Phase::Lower if arrived => Phase::Open(0),
            Phase::Open(n) if n >= 3 => Phase::Done,
            Phase::Open(n) => Phase::Open(n + 1),
            p => p,
        };
        command.gripper = match self.phase {
            Phase::Close(_) | Phase::Lift | Phase::OverPeg | Phase::Lower => 0.0,
            Phase::Open(_) | Phase::Done => RELEASE_OPENING,
            _ => GRASP_OPENING,
        };
        command
    }

    fn success(&self, data: &Data) -> bool {
        let ring = body_position(data, "ring");
        let off_axis = norm([ring[0] - self.peg[0], ring[1] - self.peg[1], 0.0]);
        // The peg's axis inside the ring's hole; the tube cannot pass through the peg, so this
        // holds only with the peg through the ring.
        let around = off_axis < self.radius - TUBE;
        let dropped = ring[2] < self.peg_height / 2.0;
        let released = super::gripper_opening(data) > 2.0 * TUBE + 0.008;
        around && dropped && released
    }
}
