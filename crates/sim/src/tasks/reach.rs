//! `reach`: touch a floating target with the fingertips.
//!
//! The target sits on the left camera's ray through a random pixel, at a random z-depth within
//! +-`depth_range` of the rig's distance, with a radius proportional to that depth, so that in the
//! left image it looks the same at every depth: only stereo (or motion of the gripper relative to
//! it) tells how far away it is. It does not collide; success is the tool centre point stopped
//! inside it.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{AimMetrics, HOME, Layout, Task, body_position, step_toward};
use crate::pose::{IDENTITY, MAX_OPENING, Pose};
use crate::vec3::{Vec3, add, dot, norm, scale, sub};
use crate::{Data, SimError, StereoPair};

#[derive(Debug, Clone)]
pub struct Reach {
    /// Radius / z-depth (the target's angular size).
    pub angular_radius: f64,
    /// Half-width of the z-depth interval around the rig distance (metres).
    pub depth_range: f64,
    /// Expert speed, metres per control step.
    pub speed: f64,
    target: Vec3,
    radius: f64,
}

impl Default for Reach {
    fn default() -> Self {
        Self {
            angular_radius: 0.06,
            depth_range: 0.2,
            speed: 0.05,
            target: [0.0; 3],
            radius: 0.0,
        }
    }
}

/// A touch: the gripper slower than this (m/s; 5 mm per control step at 10 Hz, a tenth of the
/// expert's speed).
const MAX_TOUCH_SPEED: f64 = 0.05;

impl Reach {
    /// The target's centre (world) and radius, as the last `sample` placed it.
    pub fn target(&self) -> (Vec3, f64) {
        (self.target, self.radius)
    }
}

impl Task for Reach {
    fn object_material(&self) -> &'static str {
        "ball"
    }

    fn instruction(&self) -> &'static str {
        "touch the red ball with the fingertips"
    }

    fn max_steps(&self) -> usize {
        30
    }

    fn sample(&mut self, rng: &mut ChaCha8Rng, rig: &StereoPair) -> Result<Layout, SimError> {
        let k = rig.intrinsics;
        let rig_distance = crate::vec3::norm(sub(crate::rig::WORKSPACE_CENTRE, rig.left.position));
        let near = rig_distance - self.depth_range;
        let far = rig_distance + self.depth_range;
        for _ in 0..1000 {
            let u = rng.random_range(0.2..0.8) * k.width as f64;
            let v = rng.random_range(0.25..0.75) * k.height as f64;
            let ray = rig.left.ray(&k, u, v);
            let at = |depth: f64| add(rig.left.position, scale(ray, depth));
            // A pixel is used only if its whole ray segment is reachable, so that the depth drawn
            // next is independent of where the target appears (rejecting by depth would leak a
            // monocular prior: low pixels could only be near). Reachability is linear in depth
            // along the ray, so the two ends decide it. Clearance from HOME, |o + r d - HOME| >
            // 2 a d, is g(d) = A d^2 + B d + C > 0 with A = |r|^2 - 4 a^2 > 0: its minimum on the
            // segment decides it.
            let reachable = |depth: f64| {
                let [x, y, z] = at(depth);
                z > self.angular_radius * depth + 0.03 && x.abs() < 0.45 && y.abs() < 0.35
            };
            let offset = sub(rig.left.position, HOME);
            let a = 2.0 * self.angular_radius;
            let (qa, qb, qc) = (dot(ray, ray) - a * a, 2.0 * dot(offset, ray), dot(offset, offset));
            let closest = (-qb / (2.0 * qa)).clamp(near, far);
            let clear = qa * closest * closest + qb * closest + qc > 0.0;
            if reachable(near) && reachable(far) && clear {
                let depth = rng.random_range(near..far);
                let point = at(depth);
                let radius = self.angular_radius * depth;
                self.target = point;
                self.radius = radius;
                let [x, y, z] = point;
                let start = [
                    HOME[0] + rng.random_range(-0.03..0.03),
                    HOME[1] + rng.random_range(-0.03..0.03),
                    HOME[2] + rng.random_range(-0.03..0.03),
                ];
                return Ok(Layout {
                    assets: r#"<texture name="ball" type="cube" builtin="checker" rgb1="0.85 0.1 0.1" rgb2="0.95 0.75 0.2" width="32" height="32"/>
  <material name="ball" texture="ball"/>"#
                        .into(),
                    objects: format!(
                        r#"<body name="target" mocap="true" pos="{x} {y} {z}"><geom name="target" type="sphere" size="{radius}" material="ball" contype="0" conaffinity="0"/></body>"#
                    ),
                    gripper_start: Pose {
                        position: start,
                        rotation: IDENTITY,
                        gripper: MAX_OPENING / 2.0,
                    },
                });
            }
        }
        Err(SimError::Placement)
    }

    fn expert(&mut self, _data: &Data, last_command: &Pose) -> Pose {
        Pose {
            position: step_toward(last_command.position, self.target, self.speed),
            ..*last_command
        }
    }

    /// The tool centre point is inside the target and the gripper has stopped there: passing
    /// through on the way (a sweep along the line of sight, which needs no depth) is not a touch.
    fn success(&self, data: &Data) -> bool {
        norm(sub(body_position(data, "gripper"), self.target)) < self.radius
            && super::gripper_speed(data) < MAX_TOUCH_SPEED
    }

    /// The aim's error to the target along the left camera's optical axis (`depth`, positive
    /// beyond the target) and across it (`lateral`), in target radii.
    fn aim_metrics(&self, rig: &StereoPair, aim: Vec3) -> AimMetrics {
        let d = sub(aim, self.target);
        let along = dot(d, rig.left.forward());
        let across = (dot(d, d) - along * along).max(0.0).sqrt();
        AimMetrics::from([("depth", along / self.radius), ("lateral", across / self.radius)])
    }

    fn aim_metrics_doc(&self) -> Option<&'static str> {
        Some(
            "where the chunk sampled from the first observation ends, against the target: along the left camera's optical axis (depth) and across it (lateral), in target radii; a depth-blind policy spreads its depth errors over the task's depth interval (a median near 2 on the default rig) while its lateral errors stay small",
        )
    }
}
