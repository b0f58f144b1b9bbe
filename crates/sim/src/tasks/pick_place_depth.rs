//! `pick-place-depth`: `pick-place` made depth-ambiguous the way `reach` is. The block rests on a
//! support the cameras do not see (an invisible post standing on the table), its centre on the
//! left camera's ray through a random pixel at a random z-depth, its size proportional to that
//! depth: in the left image it looks the same wherever it is along the ray, and no ground contact
//! or shadow tells its height. Only stereo (or depth) tells where to close the fingers. The bin
//! stands on the table as in `pick-place`. Success: as `pick-place`.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::pick_place::{
    ASSETS, BLOCK_MATERIAL, INSTRUCTION, MAX_STEPS, SCRIPT, bin_stage, bin_xml, block_xml, in_bin, to_bin,
};
use super::pick_script::{CARRY_Z, PICK_STAGES, PickPhase};
use super::{Layout, Task, body_position, pick_start};
use crate::pose::{IDENTITY, Pose};
use crate::vec3::{Vec3, add, norm, scale, sub};
use crate::{Data, SimError, StereoPair};

#[derive(Debug, Clone)]
pub struct PickPlaceDepth {
    /// Block half-size / z-depth (its angular size in the left image).
    pub angular_size: f64,
    /// Half-width of the z-depth interval around the rig's distance (metres): 6 cm, 3 block
    /// widths; the frontview ray falls 3 cm per 5 cm of depth, and the block must stay between
    /// the table and the carry height at both ends.
    pub depth_range: f64,
    centre: Vec3,
    half: f64,
    bin: Vec3,
    phase: PickPhase,
}

impl Default for PickPlaceDepth {
    fn default() -> Self {
        Self {
            angular_size: 0.025,
            depth_range: 0.06,
            centre: [0.0; 3],
            half: 0.02,
            bin: [0.0; 3],
            phase: PickPhase::Above,
        }
    }
}

/// Where the block's centre may be: reachable, clear of the bin's side of the table, its bottom
/// at least 3 cm above the table (the support is then at least that tall) and its top 2 cm below
/// the carry height.
fn placeable([x, y, z]: Vec3, half: f64) -> bool {
    x.abs() < 0.25 && (-0.3..-0.02).contains(&y) && z - half > 0.03 && z + half < CARRY_Z - 0.02
}

impl PickPlaceDepth {
    /// The block's centre and half-size, as the last `sample` placed it.
    pub fn block(&self) -> (Vec3, f64) {
        (self.centre, self.half)
    }
}

impl Task for PickPlaceDepth {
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
        let k = rig.intrinsics;
        let rig_distance = norm(sub(crate::rig::WORKSPACE_CENTRE, rig.left.position));
        let (near, far) = (rig_distance - self.depth_range, rig_distance + self.depth_range);
        for _ in 0..1000 {
            let u = rng.random_range(0.15..0.85) * k.width as f64;
            let v = rng.random_range(0.3..0.8) * k.height as f64;
            let ray = rig.left.ray(&k, u, v);
            let at = |depth: f64| add(rig.left.position, scale(ray, depth));
            // As in `reach`: a pixel is used only if its whole ray segment is placeable (the
            // constraints are linear along the ray, so its two ends decide), so that the depth
            // drawn next is independent of where the block appears.
            let ok = |depth: f64| placeable(at(depth), self.angular_size * depth);
            let bin = [rng.random_range(-0.12..0.12), rng.random_range(0.1..0.22), 0.0];
            if !(ok(near) && ok(far)) {
                continue;
            }
            let depth = rng.random_range(near..far);
            let (centre, half) = (at(depth), self.angular_size * depth);
            self.centre = centre;
            self.half = half;
            self.bin = bin;
            // The support: a post under the block, narrower than it (the fingers close around
            // the block without touching it), drawn with alpha 0 (MuJoCo renders it nowhere).
            let [x, y, z] = centre;
            let post = (z - half) / 2.0;
            let support = format!(
                r#"<geom name="support" type="box" pos="{x} {y} {post}" size="{s} {s} {post}" rgba="0 0 0 0"/>"#,
                s = 0.6 * half
            );
            return Ok(Layout {
                assets: ASSETS.into(),
                objects: format!("{support}\n  {}\n  {}", block_xml(centre, half), bin_xml(bin)),
                gripper_start: pick_start(rng, IDENTITY),
            });
        }
        Err(SimError::Placement)
    }

    fn expert(&mut self, data: &Data, last: &Pose) -> Pose {
        let block = body_position(data, "block");
        let targets = to_bin(block, block[2], self.bin);
        SCRIPT.step(&mut self.phase, &targets, last)
    }

    fn success(&self, data: &Data) -> bool {
        in_bin(data, self.bin, self.half)
    }

    fn stages(&self) -> &'static [&'static str] {
        PICK_STAGES
    }

    fn stage(&self, data: &Data) -> usize {
        bin_stage(data, self.bin, self.half, self.centre[2])
    }
}
