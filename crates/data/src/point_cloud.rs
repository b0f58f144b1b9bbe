//! Point clouds from depth images and calibration, for the point-cloud baselines (PointNet, DP3):
//! each camera's z-depth back-projected through its intrinsics into the world frame, fused
//! across cameras, cropped to the workspace and farthest-point sampled to a fixed count. Built
//! from what a dataset stores (depth and calibration), never from simulator state, so the same
//! code serves a user's RGB-D dataset, a live rig and the benchmark.

use serde::{Deserialize, Serialize};

/// A world point (metres).
pub type Point = [f64; 3];

/// A calibrated pinhole camera with OpenCV axes (x right, y down, z forward).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    /// fx, fy, cx, cy in pixels (pixel centres at +0.5).
    pub intrinsics: [f64; 4],
    /// The camera's pose in the world: 4x4 row-major, metres, OpenCV camera axes.
    pub world_from_camera: [[f64; 4]; 4],
}

impl PinholeCamera {
    /// The world point seen at pixel (u, v) at z-depth `depth` (metres).
    pub fn back_project(&self, u: f64, v: f64, depth: f64) -> Point {
        let [fx, fy, cx, cy] = self.intrinsics;
        let camera = [(u - cx) / fx * depth, (v - cy) / fy * depth, depth];
        let m = &self.world_from_camera;
        std::array::from_fn(|r| m[r][0] * camera[0] + m[r][1] * camera[1] + m[r][2] * camera[2] + m[r][3])
    }
}

/// An axis-aligned box in the world frame (metres).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    pub min: Point,
    pub max: Point,
}

impl Bounds {
    /// The benchmark's workspace: above the table top, within reach of the gripper.
    pub const WORKSPACE: Self = Self {
        min: [-0.5, -0.4, 0.005],
        max: [0.5, 0.4, 0.6],
    };

    pub fn contains(&self, p: Point) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

/// One depth image (left camera of a view), its colour image and the camera that took them.
pub struct DepthView<'a> {
    /// (H * W) z-depths in metres, row-major from the top-left; 0 or non-finite where nothing
    /// was hit.
    pub depth: &'a [f32],
    /// (H * W) RGB in [0, 1] of the same pixels, when the cloud carries colour.
    pub rgb: Option<&'a [[f32; 3]]>,
    /// W: pixels per row.
    pub width: usize,
    pub camera: PinholeCamera,
}

/// A point with its colour (RGB in [0, 1]; zeros without colour).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColouredPoint {
    pub xyz: Point,
    pub rgb: [f32; 3],
}

/// Every pixel with a valid depth below `max_depth`, back-projected to the world.
pub fn view_points(view: &DepthView, max_depth: f32) -> Vec<ColouredPoint> {
    view.depth
        .iter()
        .enumerate()
        .filter(|(_, d)| d.is_finite() && **d > 0.0 && **d < max_depth)
        .map(|(i, d)| {
            let (u, v) = ((i % view.width) as f64 + 0.5, (i / view.width) as f64 + 0.5);
            let rgb = view.rgb.map_or([0.0; 3], |c| c[i]);
            ColouredPoint {
                xyz: view.camera.back_project(u, v, f64::from(*d)),
                rgb,
            }
        })
        .collect()
}

/// Depths beyond this (metres) are background (the sky box, the floor far below).
pub const MAX_DEPTH: f32 = 10.0;

/// The views' points fused in the world frame, cropped to `bounds`, farthest-point sampled to
/// `count` points (fewer if fewer survive the crop).
pub fn fused_cloud(views: &[DepthView], bounds: &Bounds, count: usize) -> Vec<ColouredPoint> {
    let points: Vec<ColouredPoint> = views
        .iter()
        .flat_map(|v| view_points(v, MAX_DEPTH))
        .filter(|p| bounds.contains(p.xyz))
        .collect();
    let chosen = farthest_point_indices(&points.iter().map(|p| p.xyz).collect::<Vec<_>>(), count);
    chosen.into_iter().map(|i| points[i]).collect()
}

/// Farthest point sampling (as DP3 and PointNet++ use): starts at the first point, then
/// repeatedly adds the point farthest from those chosen; the indices of the chosen points.
/// Deterministic; O(N * count).
pub fn farthest_point_indices(points: &[Point], count: usize) -> Vec<usize> {
    if points.len() <= count {
        return (0..points.len()).collect();
    }
    let distance2 = |a: Point, b: Point| (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>();
    let mut chosen = Vec::with_capacity(count);
    // Squared distances: the order is the same and no square root is needed.
    let mut nearest = vec![f64::INFINITY; points.len()];
    let mut next = 0;
    for _ in 0..count {
        chosen.push(next);
        let last = points[next];
        let mut farthest = (0, -1.0);
        for (i, p) in points.iter().enumerate() {
            nearest[i] = nearest[i].min(distance2(*p, last));
            if nearest[i] > farthest.1 {
                farthest = (i, nearest[i]);
            }
        }
        next = farthest.0;
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;

    fn distance(a: Point, b: Point) -> f64 {
        (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
    }

    #[test]
    fn farthest_point_sampling_spreads_over_clusters() {
        // Two tight clusters far apart: 2 samples must take one from each.
        let mut points: Vec<Point> = (0..50).map(|i| [i as f64 * 1e-3, 0.0, 0.0]).collect();
        points.extend((0..50).map(|i| [10.0 + i as f64 * 1e-3, 0.0, 0.0]));
        let picked = farthest_point_indices(&points, 2);
        assert!(
            points[picked[0]][0] < 1.0 && points[picked[1]][0] > 9.0,
            "{picked:?}"
        );
        // Every point is within the covering radius of the 10 picked on a line.
        let line: Vec<Point> = (0..1000).map(|i| [i as f64 / 999.0, 0.0, 0.0]).collect();
        let picked = farthest_point_indices(&line, 10);
        let radius = line
            .iter()
            .map(|p| {
                picked
                    .iter()
                    .map(|&q| distance(*p, line[q]))
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max);
        // Greedy picks 0, 1, 1/2, 1/4, 3/4 and four eighths: radius 1/16 (optimal 1/18).
        assert!((radius - 0.0625).abs() < 2e-3, "covering radius {radius}");
        assert_eq!(farthest_point_indices(&line[..5], 10).len(), 5);
        // The same input gives the same sample.
        assert_eq!(picked, farthest_point_indices(&line, 10));
    }

    /// A camera 1 m above the origin looking straight down, image right along world +x.
    fn down_camera() -> PinholeCamera {
        PinholeCamera {
            intrinsics: [100.0, 100.0, 2.0, 2.0],
            world_from_camera: [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, -1.0, 0.0, 0.0],
                [0.0, 0.0, -1.0, 1.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
        }
    }

    #[test]
    fn back_projection_follows_the_opencv_axes() {
        let camera = down_camera();
        // The principal point at depth 1 is the origin; a pixel to the right is world +x, a
        // pixel down is world -y (the camera's y points down the image).
        assert!(distance(camera.back_project(2.0, 2.0, 1.0), [0.0; 3]) < 1e-12);
        assert!(distance(camera.back_project(12.0, 2.0, 1.0), [0.1, 0.0, 0.0]) < 1e-12);
        assert!(distance(camera.back_project(2.0, 12.0, 0.5), [0.0, -0.05, 0.5]) < 1e-12);
    }

    #[test]
    fn the_fused_cloud_is_cropped_sampled_and_coloured() {
        // 4x4 image: the top half at 0.9 m (10 cm above the table), the bottom half at 1 m
        // (the table itself, below the workspace's 5 mm floor), one pixel with no return.
        let mut depth = vec![0.9f32; 8];
        depth.extend([1.0f32; 8]);
        depth[3] = 0.0;
        let rgb: Vec<[f32; 3]> = (0..16).map(|i| [i as f32 / 16.0, 0.0, 1.0]).collect();
        let view = DepthView {
            depth: &depth,
            rgb: Some(&rgb),
            width: 4,
            camera: down_camera(),
        };
        let all = fused_cloud(std::slice::from_ref(&view), &Bounds::WORKSPACE, 100);
        assert_eq!(all.len(), 7, "seven valid pixels above the table");
        assert!(all.iter().all(|p| (p.xyz[2] - 0.1).abs() < 1e-6));
        assert_eq!(all[1].rgb, [1.0 / 16.0, 0.0, 1.0]);
        let few = fused_cloud(std::slice::from_ref(&view), &Bounds::WORKSPACE, 3);
        assert_eq!(few.len(), 3);
    }
}
