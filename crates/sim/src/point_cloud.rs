//! Point clouds for the point-cloud baselines (PointNet, DP3): z-depth images back-projected
//! through each camera's intrinsics into the world frame, fused across views, cropped to the
//! workspace and farthest-point sampled to a fixed count.

use crate::rig::{CameraPose, Intrinsics};
use crate::vec3::{Vec3, add, dot, scale, sub};
use mujoco_rs::prelude::MjtObjBase;

use crate::{Data, SimError};

/// One depth image and the camera that took it.
pub struct DepthView<'a> {
    /// (H * W) z-depths in metres, row-major from the top-left; non-finite where nothing is hit.
    pub depth: &'a [f32],
    pub intrinsics: Intrinsics,
    /// The camera's pose in the world at the instant of the image.
    pub pose: CameraPose,
}

/// An axis-aligned box in the world frame (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub min: Vec3,
    pub max: Vec3,
}

impl Bounds {
    /// The benchmark's workspace: above the table top, within reach of the gripper.
    pub const WORKSPACE: Self = Self {
        min: [-0.5, -0.4, 0.005],
        max: [0.5, 0.4, 0.6],
    };

    pub fn contains(&self, p: Vec3) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

/// The world point seen at pixel (u, v) (pixel centres at +0.5) at z-depth `depth`.
pub fn back_project(pose: &CameraPose, k: &Intrinsics, u: f64, v: f64, depth: f64) -> Vec3 {
    add(pose.position, scale(pose.ray(k, u, v), depth))
}

/// Every pixel with a finite depth below `max_depth`, back-projected to the world: (N) points.
pub fn view_points(view: &DepthView, max_depth: f32) -> Vec<Vec3> {
    let k = &view.intrinsics;
    view.depth
        .iter()
        .enumerate()
        .filter(|(_, d)| d.is_finite() && **d > 0.0 && **d < max_depth)
        .map(|(i, d)| {
            let (u, v) = ((i % k.width) as f64 + 0.5, (i / k.width) as f64 + 0.5);
            back_project(&view.pose, k, u, v, *d as f64)
        })
        .collect()
}

/// Depths beyond this (metres) are background (the sky box, the floor far below).
pub const MAX_DEPTH: f32 = 10.0;

/// The views' points fused in the world frame, cropped to `bounds`, farthest-point sampled to
/// `count` points (fewer if fewer survive the crop).
pub fn fused_cloud(views: &[DepthView], bounds: &Bounds, count: usize) -> Vec<Vec3> {
    let points: Vec<Vec3> = views
        .iter()
        .flat_map(|v| view_points(v, MAX_DEPTH))
        .filter(|p| bounds.contains(*p))
        .collect();
    farthest_point_sample(&points, count)
}

/// Farthest point sampling (as DP3 and PointNet++ use): starts at the first point, then
/// repeatedly adds the point farthest from those chosen. Deterministic; O(N * count).
pub fn farthest_point_sample(points: &[Vec3], count: usize) -> Vec<Vec3> {
    if points.len() <= count {
        return points.to_vec();
    }
    let mut chosen = Vec::with_capacity(count);
    // Squared distances: the order is the same and no square root is needed.
    let mut nearest = vec![f64::INFINITY; points.len()];
    let mut next = 0;
    for _ in 0..count {
        chosen.push(points[next]);
        let last = points[next];
        let mut farthest = (0, -1.0);
        for (i, p) in points.iter().enumerate() {
            let d = dot(sub(*p, last), sub(*p, last));
            if d < nearest[i] {
                nearest[i] = d;
            }
            if nearest[i] > farthest.1 {
                farthest = (i, nearest[i]);
            }
        }
        next = farthest.0;
    }
    chosen
}

/// The world pose of the model camera `name` in the current state (a wrist camera moves with the
/// gripper). MuJoCo cameras look down their -z axis with +y up, as [`CameraPose`].
pub fn camera_pose(data: &Data, name: &str) -> Result<CameraPose, SimError> {
    let id = data
        .model()
        .name_to_id(MjtObjBase::mjOBJ_CAMERA, name)
        .ok_or_else(|| SimError::MissingCamera(name.to_string()))?;
    let m = data.cam_xmat()[id];
    Ok(CameraPose {
        position: data.cam_xpos()[id],
        x_axis: [m[0], m[3], m[6]],
        y_axis: [m[1], m[4], m[7]],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vec3::norm;

    #[test]
    fn farthest_point_sampling_spreads_over_clusters() {
        // Two tight clusters far apart: 2 samples must take one from each.
        let mut points: Vec<Vec3> = (0..50).map(|i| [i as f64 * 1e-3, 0.0, 0.0]).collect();
        points.extend((0..50).map(|i| [10.0 + i as f64 * 1e-3, 0.0, 0.0]));
        let picked = farthest_point_sample(&points, 2);
        assert!(picked[0][0] < 1.0 && picked[1][0] > 9.0, "{picked:?}");
        // Every point is within the covering radius of the 10 picked on a line.
        let line: Vec<Vec3> = (0..1000).map(|i| [i as f64 / 999.0, 0.0, 0.0]).collect();
        let picked = farthest_point_sample(&line, 10);
        let radius = line
            .iter()
            .map(|p| {
                picked
                    .iter()
                    .map(|q| norm(sub(*p, *q)))
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max);
        // Greedy picks 0, 1, 1/2, 1/4, 3/4 and four eighths: radius 1/16 (optimal 1/18).
        assert!((radius - 0.0625).abs() < 2e-3, "covering radius {radius}");
        assert_eq!(farthest_point_sample(&line[..5], 10).len(), 5);
    }

    #[test]
    fn back_projection_inverts_projection() {
        let k = Intrinsics::from_fovy(45.0, 64, 48);
        let pose = CameraPose::look_at([0.8, 0.1, 0.5], [0.0, 0.0, 0.1]);
        let point = [0.05, -0.07, 0.12];
        let [u, v, z] = pose.project(&k, point);
        let back = back_project(&pose, &k, u, v, z);
        assert!(norm(sub(back, point)) < 1e-12, "{back:?}");
    }
}
