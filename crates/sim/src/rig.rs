//! Stereo rigs: two rectified pinhole cameras (parallel optical axes, the right camera displaced
//! by the baseline along the left camera's x axis), and where the external rig stands.
//!
//! Conventions: world z up, the table top at z = 0, the robot side at -x. A MuJoCo camera looks
//! along its -z axis with +x to the image's right and +y to its top.

use serde::{Deserialize, Serialize};

use crate::vec3::{Vec3, add, cross, dot, norm, normalize, scale, sub};

/// Pinhole intrinsics in pixels (square pixels, principal point at the image centre).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// MuJoCo's camera model: `fovy` (degrees) is the vertical field of view.
    pub fn from_fovy(fovy_deg: f64, width: usize, height: usize) -> Self {
        let f = height as f64 / 2.0 / (fovy_deg.to_radians() / 2.0).tan();
        Self {
            width,
            height,
            fx: f,
            fy: f,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
        }
    }

    /// Disparity in pixels of a point at z-depth `depth_m` for a baseline of `baseline_m`.
    pub fn disparity(&self, baseline_m: f64, depth_m: f64) -> f64 {
        self.fx * baseline_m / depth_m
    }
}

/// A camera pose: position and the camera frame's axes in the world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraPose {
    pub position: Vec3,
    /// Image right.
    pub x_axis: Vec3,
    /// Image up.
    pub y_axis: Vec3,
}

impl CameraPose {
    /// A camera at `position` looking at `target`, image up as close to world +z as possible.
    pub fn look_at(position: Vec3, target: Vec3) -> Self {
        let forward = normalize(sub(target, position));
        let mut right = cross(forward, [0.0, 0.0, 1.0]);
        if norm(right) < 1e-9 {
            // looking straight down or up: image right along world -y
            right = [0.0, -1.0, 0.0];
        }
        let x_axis = normalize(right);
        Self {
            position,
            x_axis,
            y_axis: cross(x_axis, forward),
        }
    }

    /// The viewing direction (the camera's -z axis).
    pub fn forward(&self) -> Vec3 {
        cross(self.y_axis, self.x_axis)
    }

    /// The world direction of the ray through pixel (u, v) (u right, v down, pixel centres at
    /// +0.5), scaled so that its component along `forward` is 1: `position + ray * depth` is the
    /// point at z-depth `depth`.
    pub fn ray(&self, k: &Intrinsics, u: f64, v: f64) -> Vec3 {
        let x = (u - k.cx) / k.fx;
        let y = -(v - k.cy) / k.fy;
        add(add(self.forward(), scale(self.x_axis, x)), scale(self.y_axis, y))
    }

    /// (u, v, z-depth) of a world point.
    pub fn project(&self, k: &Intrinsics, point: Vec3) -> [f64; 3] {
        let d = sub(point, self.position);
        let z = dot(d, self.forward());
        [
            k.cx + k.fx * dot(d, self.x_axis) / z,
            k.cy - k.fy * dot(d, self.y_axis) / z,
            z,
        ]
    }

    /// This camera as a calibrated pinhole camera with OpenCV axes (x right, y down, z
    /// forward), the convention datasets store extrinsics in.
    pub fn pinhole(&self, k: &Intrinsics) -> sp_data::point_cloud::PinholeCamera {
        let (down, forward) = (scale(self.y_axis, -1.0), self.forward());
        let row = |r: usize| [self.x_axis[r], down[r], forward[r], self.position[r]];
        sp_data::point_cloud::PinholeCamera {
            intrinsics: [k.fx, k.fy, k.cx, k.cy],
            world_from_camera: [row(0), row(1), row(2), [0.0, 0.0, 0.0, 1.0]],
        }
    }

    /// MJCF attributes `pos="..." xyaxes="..."`.
    pub fn mjcf(&self) -> String {
        let f = |v: Vec3| format!("{:.6} {:.6} {:.6}", v[0], v[1], v[2]);
        format!(
            r#"pos="{}" xyaxes="{} {}""#,
            f(self.position),
            f(self.x_axis),
            f(self.y_axis)
        )
    }
}

/// The paper's named viewing angles of the external camera (fig. 5): azimuth around the
/// workspace (0 = in front of the table, facing the robot) and elevation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ViewAngle {
    Frontview,
    AgentviewLeft,
    AgentviewRight,
    SideviewLeft,
    SideviewRight,
    FrontviewHigh,
    AgentviewLeftHigh,
    AgentviewRightHigh,
    SideviewLeftHigh,
    SideviewRightHigh,
}

impl ViewAngle {
    pub const ALL: [ViewAngle; 10] = [
        Self::Frontview,
        Self::AgentviewLeft,
        Self::AgentviewRight,
        Self::SideviewLeft,
        Self::SideviewRight,
        Self::FrontviewHigh,
        Self::AgentviewLeftHigh,
        Self::AgentviewRightHigh,
        Self::SideviewLeftHigh,
        Self::SideviewRightHigh,
    ];

    /// The serde (and command-line) name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Frontview => "frontview",
            Self::AgentviewLeft => "agentview-left",
            Self::AgentviewRight => "agentview-right",
            Self::SideviewLeft => "sideview-left",
            Self::SideviewRight => "sideview-right",
            Self::FrontviewHigh => "frontview-high",
            Self::AgentviewLeftHigh => "agentview-left-high",
            Self::AgentviewRightHigh => "agentview-right-high",
            Self::SideviewLeftHigh => "sideview-left-high",
            Self::SideviewRightHigh => "sideview-right-high",
        }
    }

    /// (azimuth, elevation) in degrees.
    pub fn azimuth_elevation(self) -> (f64, f64) {
        let (azimuth, high) = match self {
            Self::Frontview => (0.0, false),
            Self::AgentviewLeft => (45.0, false),
            Self::AgentviewRight => (-45.0, false),
            Self::SideviewLeft => (90.0, false),
            Self::SideviewRight => (-90.0, false),
            Self::FrontviewHigh => (0.0, true),
            Self::AgentviewLeftHigh => (45.0, true),
            Self::AgentviewRightHigh => (-45.0, true),
            Self::SideviewLeftHigh => (90.0, true),
            Self::SideviewRightHigh => (-90.0, true),
        };
        (azimuth, if high { 60.0 } else { 30.0 })
    }
}

impl std::fmt::Display for ViewAngle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The external stereo camera: where it stands and its optics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RigConfig {
    /// Metres between the optical centres (9 cm default: r = 0.11 at 0.8 m, inside the paper's
    /// band [0.09, 0.13]; DESIGN.md's 6 cm is r = 0.075, below it; the paper sweeps 2-10 cm).
    pub baseline_m: f64,
    /// Metres from the rig centre to the workspace centre (0.6-1.0 in the paper's study).
    pub distance_m: f64,
    pub angle: ViewAngle,
    /// Vertical field of view, degrees.
    pub fovy_deg: f64,
    /// (H, W) of the images.
    pub image_size: [usize; 2],
}

impl Default for RigConfig {
    fn default() -> Self {
        Self {
            baseline_m: 0.09,
            distance_m: 0.8,
            angle: ViewAngle::Frontview,
            fovy_deg: 45.0,
            image_size: [64, 64],
        }
    }
}

/// The point every external rig looks at.
pub const WORKSPACE_CENTRE: Vec3 = [0.0, 0.0, 0.15];

/// A rectified pair: both cameras share the orientation; the right one sits `baseline` along +x.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StereoPair {
    pub left: CameraPose,
    pub right: CameraPose,
    pub intrinsics: Intrinsics,
    pub baseline_m: f64,
}

impl StereoPair {
    /// Two cameras `baseline_m` apart, centred on `centre`, with `centre_pose`'s orientation.
    pub fn around(centre_pose: CameraPose, baseline_m: f64, intrinsics: Intrinsics) -> Self {
        let offset = scale(centre_pose.x_axis, baseline_m / 2.0);
        let at = |position| CameraPose {
            position,
            ..centre_pose
        };
        Self {
            left: at(sub(centre_pose.position, offset)),
            right: at(add(centre_pose.position, offset)),
            intrinsics,
            baseline_m,
        }
    }

    /// The external rig of `config`, looking at the workspace centre.
    pub fn external(config: &RigConfig) -> Self {
        let (azimuth, elevation) = config.angle.azimuth_elevation();
        let (az, el) = (azimuth.to_radians(), elevation.to_radians());
        let direction = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        let centre = add(WORKSPACE_CENTRE, scale(direction, config.distance_m));
        let [h, w] = config.image_size;
        Self::around(
            CameraPose::look_at(centre, WORKSPACE_CENTRE),
            config.baseline_m,
            Intrinsics::from_fovy(config.fovy_deg, w, h),
        )
    }

    /// The right camera's pose in the left camera's frame, as a 4x4 row-major transform
    /// (rectified: identity rotation, translation (baseline, 0, 0)).
    pub fn left_from_right(&self) -> [[f64; 4]; 4] {
        [
            [1.0, 0.0, 0.0, self.baseline_m],
            [0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_projects_with_the_disparity_of_its_depth() {
        let pair = StereoPair::external(&RigConfig::default());
        let k = pair.intrinsics;
        let point = [0.05, -0.03, 0.1];
        let [ul, vl, zl] = pair.left.project(&k, point);
        let [ur, vr, zr] = pair.right.project(&k, point);
        assert!((vl - vr).abs() < 1e-9, "rectified: same row");
        assert!((zl - zr).abs() < 1e-9, "parallel axes: same depth");
        assert!((ul - ur - k.disparity(pair.baseline_m, zl)).abs() < 1e-9);
        assert!(ul > ur, "the right camera sees the point further left");
    }

    #[test]
    fn rays_reach_the_point_at_their_depth() {
        let pair = StereoPair::external(&RigConfig::default());
        let k = pair.intrinsics;
        let ray = pair.left.ray(&k, 10.5, 50.25);
        let point = add(pair.left.position, scale(ray, 0.7));
        let [u, v, z] = pair.left.project(&k, point);
        assert!((u - 10.5).abs() < 1e-9 && (v - 50.25).abs() < 1e-9 && (z - 0.7).abs() < 1e-9);
    }

    #[test]
    fn the_pinhole_calibration_back_projects_what_the_pose_projects() {
        let pair = StereoPair::external(&RigConfig::default());
        let k = pair.intrinsics;
        let point = [0.05, -0.07, 0.12];
        let [u, v, z] = pair.left.project(&k, point);
        let back = pair.left.pinhole(&k).back_project(u, v, z);
        assert!(norm(sub(back, point)) < 1e-12, "{back:?}");
    }

    #[test]
    fn angle_names_are_their_serde_names() {
        for angle in ViewAngle::ALL {
            let json = serde_json::to_string(&angle).unwrap();
            assert_eq!(json.trim_matches('"'), angle.name());
        }
    }

    #[test]
    fn every_named_angle_looks_at_the_workspace_centre_from_its_distance() {
        for angle in ViewAngle::ALL {
            let config = RigConfig {
                angle,
                distance_m: 0.9,
                ..RigConfig::default()
            };
            let pair = StereoPair::external(&config);
            let k = pair.intrinsics;
            let [u, v, z] = pair.left.project(&k, WORKSPACE_CENTRE);
            // the centre is half a baseline off the left camera's axis
            assert!((v - k.cy).abs() < 1e-6, "{angle:?}");
            assert!(
                (u - k.cx - k.fx * config.baseline_m / 2.0 / z).abs() < 1e-6,
                "{angle:?}"
            );
            assert!((z - 0.9).abs() < 1e-3, "{angle:?}: depth {z}");
        }
    }
}
