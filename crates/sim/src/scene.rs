//! The MJCF of a benchmark scene: a textured table, a floating parallel-jaw gripper driven by a
//! mocap body through a weld (finger position actuators, real contacts and friction), the
//! external stereo rig, an optional wrist stereo rig, and the task's objects.
//!
//! The gripper body's origin is the tool centre point between the fingertips; with the identity
//! orientation the fingers point down (-z) and open along y.

use sp_data::lerobot::Side;
use sp_data::lerobot::keys::camera_name;

use crate::pose::{MAX_OPENING, Pose};
use crate::rig::{CameraPose, Intrinsics, StereoPair};

/// Baseline of the wrist stereo camera (metres).
pub const WRIST_BASELINE: f64 = 0.02;
/// Camera names: `<view>_left` / `<view>_right`.
pub const EXTERNAL_VIEW: &str = "front";
pub const WRIST_VIEW: &str = "wrist";

/// What a scene holds besides the table and the gripper.
#[derive(Debug, Clone)]
pub struct SceneSpec {
    pub external: StereoPair,
    pub wrist: bool,
    /// Extra `<asset>` children.
    pub assets: String,
    /// Extra `<worldbody>` children (the task's objects).
    pub objects: String,
    pub gripper_start: Pose,
}

/// The wrist pair in the gripper's frame: above the palm, looking down the fingers.
pub fn wrist_pair(intrinsics: Intrinsics) -> StereoPair {
    let centre = CameraPose {
        position: [0.0, 0.07, 0.16],
        x_axis: [1.0, 0.0, 0.0],
        // Unit length, as MuJoCo normalises `xyaxes`: the calibration must be the camera it renders.
        y_axis: crate::vec3::normalize([0.0, 0.96, -0.27]),
    };
    StereoPair::around(centre, WRIST_BASELINE, intrinsics)
}

fn fovy(k: &Intrinsics) -> f64 {
    (2.0 * (k.height as f64 / 2.0 / k.fy).atan()).to_degrees()
}

fn cameras(view: &str, pair: &StereoPair) -> String {
    let f = fovy(&pair.intrinsics);
    format!(
        r#"<camera name="{}" {} fovy="{f:.6}"/>
<camera name="{}" {} fovy="{f:.6}"/>"#,
        camera_name(view, Side::Left),
        pair.left.mjcf(),
        camera_name(view, Side::Right),
        pair.right.mjcf()
    )
}

pub fn scene_xml(spec: &SceneSpec) -> String {
    let k = spec.external.intrinsics;
    let (w, h) = (k.width, k.height);
    let p = spec.gripper_start.position;
    let q = spec.gripper_start.quaternion();
    let pose = format!(
        r#"pos="{} {} {}" quat="{} {} {} {}""#,
        p[0], p[1], p[2], q[0], q[1], q[2], q[3]
    );
    let half = MAX_OPENING / 2.0;
    let wrist = if spec.wrist {
        cameras(WRIST_VIEW, &wrist_pair(k))
    } else {
        String::new()
    };
    let external = cameras(EXTERNAL_VIEW, &spec.external);
    format!(
        r#"<mujoco model="stereopolicy">
<compiler angle="radian" autolimits="true"/>
<option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
<visual>
  <quality offsamples="0" shadowsize="0"/>
  <global offwidth="{w}" offheight="{h}"/>
  <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  <map znear="0.01" zfar="50"/>
</visual>
<asset>
  <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.6 0.7" rgb2="0.15 0.15 0.2" width="64" height="64"/>
  <texture name="wood" type="2d" builtin="checker" rgb1="0.62 0.5 0.36" rgb2="0.5 0.39 0.27" mark="random" random="0.25" markrgb="0.85 0.8 0.7" width="512" height="512"/>
  <material name="table" texture="wood" texrepeat="5 4"/>
  <texture name="ground" type="2d" builtin="flat" rgb1="0.3 0.32 0.35" mark="random" random="0.2" markrgb="0.55 0.55 0.6" width="256" height="256"/>
  <material name="ground" texture="ground" texrepeat="8 8"/>
  <material name="gripper" rgba="0.22 0.22 0.25 1"/>
  <material name="finger" rgba="0.75 0.75 0.78 1"/>
  {assets}
</asset>
<worldbody>
  <light pos="0.3 0.2 1.6" dir="-0.2 -0.1 -1" diffuse="0.5 0.5 0.5" castshadow="false"/>
  <geom name="ground" type="plane" size="3 3 0.1" pos="0 0 -0.75" material="ground" contype="0" conaffinity="0"/>
  <body name="table" pos="0 0 -0.025">
    <geom name="table_top" type="box" size="0.45 0.35 0.025" material="table" friction="1 0.005 0.0001"/>
    <geom type="box" size="0.025 0.025 0.36" pos="0.4 0.3 -0.385" material="gripper"/>
    <geom type="box" size="0.025 0.025 0.36" pos="-0.4 0.3 -0.385" material="gripper"/>
    <geom type="box" size="0.025 0.025 0.36" pos="0.4 -0.3 -0.385" material="gripper"/>
    <geom type="box" size="0.025 0.025 0.36" pos="-0.4 -0.3 -0.385" material="gripper"/>
  </body>
  <body name="gripper_target" mocap="true" {pose}/>
  <body name="gripper" {pose} gravcomp="1">
    <freejoint name="gripper_free"/>
    <site name="tcp" size="0.004" rgba="1 0 0 0"/>
    <geom name="palm" type="box" size="0.05 0.014 0.015" pos="0 0 0.095" material="gripper" mass="0.4"/>
    <geom name="mount" type="cylinder" size="0.018 0.04" pos="0 0 0.15" material="gripper" mass="0.1"/>
    <body name="finger_left" pos="0 0 0" gravcomp="1">
      <joint name="finger_left" type="slide" axis="0 1 0" range="0 {half}" damping="2" armature="0.01"/>
      <geom name="finger_left" type="box" size="0.01 0.006 0.045" pos="0 0.007 0.04" material="finger" friction="2 0.01 0.0001" mass="0.05" condim="4"/>
    </body>
    <body name="finger_right" pos="0 0 0" gravcomp="1">
      <joint name="finger_right" type="slide" axis="0 -1 0" range="0 {half}" damping="2" armature="0.01"/>
      <geom name="finger_right" type="box" size="0.01 0.006 0.045" pos="0 -0.007 0.04" material="finger" friction="2 0.01 0.0001" mass="0.05" condim="4"/>
    </body>
    {wrist}
  </body>
  {external}
  {objects}
</worldbody>
<equality>
  <weld body1="gripper_target" body2="gripper" solref="0.01 1" solimp="0.95 0.99 0.001"/>
</equality>
<contact>
  <exclude body1="gripper" body2="finger_left"/>
  <exclude body1="gripper" body2="finger_right"/>
</contact>
<actuator>
  <position name="finger_left" joint="finger_left" kp="300" ctrlrange="0 {half}" forcerange="-20 20"/>
  <position name="finger_right" joint="finger_right" kp="300" ctrlrange="0 {half}" forcerange="-20 20"/>
</actuator>
</mujoco>
"#,
        assets = spec.assets,
        objects = spec.objects,
    )
}
