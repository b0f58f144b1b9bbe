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
//!
//! `hang-depth` ([`Hang::depth_ambiguous`]) makes the peg depth-ambiguous the way `reach` is:
//! its top on the left camera's ray through a random pixel at a random z-depth, its size
//! proportional to that depth, standing on a support the cameras do not see (alpha 0), so that
//! in one image it looks the same wherever it is along the ray. The ring lies on the table.

use std::f64::consts::PI;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::insert::YAW_90;
use super::pick_script::{CARRY_Z, PICK_STAGES, PickPhase, PickScript, PickTargets, pick_stage};
use super::{Layout, Task, body_position, pick_start};
use crate::pose::Pose;
use crate::vec3::{Vec3, norm, sub};
use crate::{Data, SimError, StereoPair};

/// Capsules that make up the ring.
const SEGMENTS: usize = 16;
/// Radius of the ring's tube (metres).
const TUBE: f64 = 0.006;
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

/// The expert settles 2 steps around the rim before closing; arrivals within 3 mm.
const SCRIPT: PickScript = PickScript {
    settle_steps: 2,
    tolerance: 0.003,
    speed: 0.04,
    grasp_opening: GRASP_OPENING,
    release_opening: RELEASE_OPENING,
};

#[derive(Debug, Clone)]
pub struct Hang {
    /// Ring radius / distance to the camera.
    pub angular_size: f64,
    /// Ring radius (centre of the tube).
    radius: f64,
    /// Peg: base position, radius, height.
    peg: Vec3,
    peg_radius: f64,
    peg_height: f64,
    /// Half-width of the peg top's z-depth interval on its camera ray (metres); None: the peg
    /// stands on the table.
    pub peg_depth_range: Option<f64>,
    /// Ring centre minus gripper position, measured while lifting.
    offset: Vec3,
    phase: PickPhase,
}

impl Default for Hang {
    fn default() -> Self {
        Self {
            angular_size: 0.045,
            radius: 0.035,
            peg: [0.0; 3],
            peg_radius: 0.008,
            peg_height: 0.1,
            peg_depth_range: None,
            offset: [0.0; 3],
            phase: PickPhase::Above,
        }
    }
}

impl Hang {
    /// Whether the peg's axis passes through the hole of the ring centred at `ring`.
    fn around_peg_axis(&self, ring: Vec3) -> bool {
        norm([ring[0] - self.peg[0], ring[1] - self.peg[1], 0.0]) < self.radius - TUBE
    }

    /// `hang-depth`: the peg on an unseen support, on the camera ray at a random depth within
    /// +-3.5 cm (the ring's hole leaves 2-3.5 cm around the peg; along the frontview ray the
    /// base falls 6 cm per 10 cm of depth, and must stay between 1.5 and 7.5 cm high).
    pub fn depth_ambiguous() -> Self {
        Self {
            peg_depth_range: Some(0.035),
            ..Self::default()
        }
    }

    /// The peg's base (centre of its bottom), radius and height, as the last `sample` placed it.
    pub fn peg(&self) -> (Vec3, f64, f64) {
        (self.peg, self.peg_radius, self.peg_height)
    }

    /// The peg of `hang-depth`: its top on the ray through a random pixel at a random depth, its
    /// radius and height proportional to that depth. None when the pixel's ray segment leaves
    /// the peg region at either end, or passes nearer than `clearance` to the ring at any depth
    /// (then the depth drawn is independent of the pixel, as in `reach`).
    fn peg_on_ray(
        &self,
        rng: &mut ChaCha8Rng,
        rig: &StereoPair,
        range: f64,
        ring: Vec3,
        clearance: f64,
    ) -> Option<(Vec3, f64, f64)> {
        let k = rig.intrinsics;
        let rig_distance = norm(sub(crate::rig::WORKSPACE_CENTRE, rig.left.position));
        let u = rng.random_range(0.5..0.95) * k.width as f64;
        let v = rng.random_range(0.1..0.7) * k.height as f64;
        let ray = rig.left.ray(&k, u, v);
        let top = |depth: f64| crate::vec3::add(rig.left.position, crate::vec3::scale(ray, depth));
        // The base 1.5 .. 7.5 cm above the table, so that the carried ring clears the top.
        let placeable = |depth: f64| {
            let [x, y, z] = top(depth);
            let base = z - PEG_HEIGHT_PER_METRE * depth;
            x.abs() < 0.2 && (0.06..0.24).contains(&y) && (0.015..0.075).contains(&base)
        };
        let (near, far) = (rig_distance - range, rig_distance + range);
        // The segment's closest approach to the ring, in the table plane.
        let (a, b) = (top(near), top(far));
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let t = (((ring[0] - a[0]) * dx + (ring[1] - a[1]) * dy) / (dx * dx + dy * dy).max(1e-12))
            .clamp(0.0, 1.0);
        let closest = norm([a[0] + t * dx - ring[0], a[1] + t * dy - ring[1], 0.0]);
        if !(placeable(near) && placeable(far)) || closest < clearance {
            return None;
        }
        let depth = rng.random_range(near..far);
        let height = PEG_HEIGHT_PER_METRE * depth;
        let [x, y, z] = top(depth);
        Some(([x, y, z - height], PEG_RADIUS_PER_METRE * depth, height))
    }
}

/// The least distance between the ring's and the peg's centres on the table plane (metres).
const RING_PEG_CLEARANCE: f64 = 0.17;

/// The peg's height and radius per metre of distance from the camera.
const PEG_HEIGHT_PER_METRE: f64 = 0.11;
const PEG_RADIUS_PER_METRE: f64 = 0.008;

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
    fn object_material(&self) -> &'static str {
        "ring"
    }

    fn instruction(&self) -> &'static str {
        "hang the ring on the peg"
    }

    fn max_steps(&self) -> usize {
        100
    }

    fn sample(&mut self, rng: &mut ChaCha8Rng, rig: &StereoPair) -> Result<Layout, SimError> {
        self.phase = PickPhase::Above;
        let camera = rig.left.position;
        for _ in 0..1000 {
            let ring = [rng.random_range(-0.12..0.12), rng.random_range(-0.2..-0.06), 0.0];
            let (peg, peg_radius, peg_height) = match self.peg_depth_range {
                None => {
                    let peg = [rng.random_range(-0.12..0.12), rng.random_range(0.06..0.2), 0.0];
                    let peg_distance = norm(sub(peg, camera));
                    (
                        peg,
                        (PEG_RADIUS_PER_METRE * peg_distance).clamp(0.0045, 0.007),
                        (PEG_HEIGHT_PER_METRE * peg_distance).clamp(0.07, 0.12),
                    )
                }
                Some(range) => match self.peg_on_ray(rng, rig, range, ring, RING_PEG_CLEARANCE) {
                    Some(peg) => peg,
                    None => continue,
                },
            };
            if norm(sub(ring, [peg[0], peg[1], 0.0])) < RING_PEG_CLEARANCE {
                continue;
            }
            self.radius = (self.angular_size * norm(sub(ring, camera))).clamp(0.033, 0.045);
            self.peg = peg;
            self.peg_radius = peg_radius;
            self.peg_height = peg_height;
            let (rx, ry) = (ring[0], ring[1]);
            let [px, py, pz] = peg;
            let (pr, ph) = (self.peg_radius, self.peg_height / 2.0);
            // hang-depth's support under the peg's base: drawn nowhere (alpha 0).
            let support = if pz > 0.0 {
                format!(
                    r#"<geom name="support" type="box" pos="{px} {py} {h}" size="{s} {s} {h}" rgba="0 0 0 0"/>"#,
                    h = pz / 2.0,
                    s = 2.0 * pr,
                )
            } else {
                String::new()
            };
            let objects = format!(
                r#"{support}<body name="ring" pos="{rx} {ry} {TUBE}"><freejoint/>{}</body>
  <body name="peg" pos="{px} {py} {pz}">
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
        if self.phase == PickPhase::Lift {
            // Where the ring hangs in the grasp, for carrying it over the peg.
            self.offset = sub(ring, body_position(data, "gripper"));
        }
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
        let targets = PickTargets {
            above: [rim[0], rim[1], 0.08],
            grasp: [rim[0], rim[1], grasp_z],
            over_goal: over_peg(CARRY_Z),
            release: over_peg(self.peg[2] + self.peg_height - RELEASE_BELOW_TOP - self.offset[2]),
        };
        SCRIPT.step(&mut self.phase, &targets, last)
    }

    fn success(&self, data: &Data) -> bool {
        let ring = body_position(data, "ring");
        // The peg's axis inside the ring's hole; the tube cannot pass through the peg, so this
        // holds only with the peg through the ring.
        let dropped = ring[2] < self.peg[2] + self.peg_height / 2.0;
        let released = super::gripper_opening(data) > 2.0 * TUBE + 0.008;
        self.around_peg_axis(ring) && dropped && released
    }

    fn stages(&self) -> &'static [&'static str] {
        PICK_STAGES
    }

    /// Over the goal: the peg's axis inside the ring's hole, at any height.
    fn stage(&self, data: &Data) -> usize {
        let ring = body_position(data, "ring");
        pick_stage(ring[2], TUBE, self.around_peg_axis(ring), self.success(data))
    }
}
