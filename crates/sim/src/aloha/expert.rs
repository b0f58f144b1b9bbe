//! Scripted experts for the ALOHA tasks, made as ACT made its demonstrations: timed
//! end-effector waypoints (position, orientation, gripper) for each arm, interpolated and fed to
//! the mocap bodies of gym-aloha's end-effector model, whose welds drag the arms along; the
//! joint positions that result (and the gripper commands) are the joint-space actions, replayed
//! on the joint-controlled model ([`super::AlohaEnv`]) from the same seed. An episode counts as
//! an expert demonstration only when the replay reaches the task's last reward stage.
//!
//! The waypoints (times in 50 Hz control steps, offsets in metres) follow ACT's scripted
//! policies for these tasks (Zhao et al. 2023, `scripted_policy.py`): the right arm picks, the
//! arms meet above the table's centre. Ours beyond them, closed loop on privileged state as
//! scripted experts may be (ACT's scripts are open loop, and users report them failing under
//! MuJoCo 3, tonyzhaozh/act#37 and #45): the fingers are centred over each part before they
//! close ([`centre_grasps`]), the transfer's receiving gripper aims at the held cube, and the
//! insertion's closing phase servos the parts' poses ([`servo_insertion`]).

use std::sync::Arc;

use mujoco_rs::prelude::*;

use super::{
    ACTION_DIM, AlohaEnv, AlohaTask, CONTROL_DT, MAX_REWARD, START_ARM_POSE, assets,
    unnormalize_gripper_position,
};
use crate::vec3::{add, cross, dot, norm, scale, sub};
use crate::{Data, SimError};

/// When the transfer's left arm aims at the cube the right arm holds (it has arrived at the
/// meeting point), and when the insertion's arms, both parts lifted, aim the peg at the socket.
const HANDOVER_AIM_STEP: usize = 220;
const INSERTION_AIM_STEP: usize = 240;

/// Control steps of a scripted episode (ACT's episode length for these tasks, and the
/// evaluation's).
pub const EPISODE_STEPS: usize = super::MAX_STEPS;

/// An arm's target at step `t`.
#[derive(Debug, Clone, Copy)]
struct Waypoint {
    t: usize,
    xyz: [f64; 3],
    /// (w, x, y, z)
    quat: [f64; 4],
    /// [0 closed, 1 open]
    gripper: f64,
}

/// Hamilton product a * b.
fn mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// The rotation of `degrees` about the unit `axis`.
fn rotation(axis: [f64; 3], degrees: f64) -> [f64; 4] {
    let half = degrees.to_radians() / 2.0;
    [
        half.cos(),
        axis[0] * half.sin(),
        axis[1] * half.sin(),
        axis[2] * half.sin(),
    ]
}

fn conjugate(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

/// `v` rotated by the unit quaternion `q`.
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let r = mul(mul(q, [0.0, v[0], v[1], v[2]]), conjugate(q));
    [r[1], r[2], r[3]]
}

/// The rotation that turns the unit vector `from` towards the unit vector `to` by `fraction`
/// of the angle between them, at most `max_degrees`, about their common normal (no twist).
fn swing_towards(from: [f64; 3], to: [f64; 3], fraction: f64, max_degrees: f64) -> [f64; 4] {
    let axis = cross(from, to);
    let sin = norm(axis);
    if sin < 1e-12 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let degrees = (sin.atan2(dot(from, to)).to_degrees() * fraction).min(max_degrees);
    rotation(scale(axis, 1.0 / sin), degrees)
}

/// Linear between the waypoints around `t` (the quaternion renormalised), held after the last.
fn interpolate(path: &[Waypoint], t: usize) -> Waypoint {
    let next = path.iter().position(|w| w.t > t);
    match next {
        None | Some(0) => path[path.len() - 1],
        Some(i) => {
            let (a, b) = (path[i - 1], path[i]);
            let f = (t - a.t) as f64 / (b.t - a.t) as f64;
            let lerp = |x: f64, y: f64| x + (y - x) * f;
            let quat: [f64; 4] = std::array::from_fn(|k| lerp(a.quat[k], b.quat[k]));
            let n = quat.iter().map(|v| v * v).sum::<f64>().sqrt();
            Waypoint {
                t,
                xyz: std::array::from_fn(|k| lerp(a.xyz[k], b.xyz[k])),
                quat: quat.map(|v| v / n),
                gripper: lerp(a.gripper, b.gripper),
            }
        }
    }
}

/// (left, right) waypoints for `task` from the arms' start poses and the objects' positions.
fn waypoints(task: AlohaTask, start: [Waypoint; 2], objects: &[[f64; 3]]) -> [Vec<Waypoint>; 2] {
    let [left, right] = start;
    let at = |t: usize, xyz: [f64; 3], quat: [f64; 4], gripper: f64| Waypoint {
        t,
        xyz,
        quat,
        gripper,
    };
    match task {
        AlohaTask::TransferCube => {
            let cube = objects[0];
            let pick = mul(right.quat, rotation([0.0, 1.0, 0.0], -60.0));
            let meet = [0.0, 0.5, 0.25];
            let receive = rotation([1.0, 0.0, 0.0], 90.0);
            [
                vec![
                    left,
                    at(100, add(meet, [-0.1, 0.0, -0.02]), receive, 1.0),
                    at(260, add(meet, [0.02, 0.0, -0.02]), receive, 1.0),
                    at(310, add(meet, [0.02, 0.0, -0.02]), receive, 0.0),
                    at(360, add(meet, [-0.1, 0.0, -0.02]), receive, 0.0),
                    at(400, add(meet, [-0.1, 0.0, -0.02]), receive, 0.0),
                ],
                vec![
                    right,
                    at(90, add(cube, [0.0, 0.0, 0.08]), pick, 1.0),
                    // 1.5 cm deeper than ACT's -0.015: in MuJoCo 3.17 the shallower grasp slips
                    at(130, add(cube, [0.0, 0.0, -0.03]), pick, 1.0),
                    at(170, add(cube, [0.0, 0.0, -0.03]), pick, 0.0),
                    at(200, add(meet, [0.05, 0.0, 0.0]), pick, 0.0),
                    at(220, meet, pick, 0.0),
                    at(310, meet, pick, 1.0),
                    at(360, add(meet, [0.1, 0.0, 0.0]), pick, 1.0),
                    at(400, add(meet, [0.1, 0.0, 0.0]), pick, 1.0),
                ],
            ]
        }
        AlohaTask::Insertion => {
            let (peg, socket) = (objects[0], objects[1]);
            let pick_right = mul(right.quat, rotation([0.0, 1.0, 0.0], -60.0));
            let pick_left = mul(left.quat, rotation([0.0, 1.0, 0.0], 60.0));
            let meet = [0.0, 0.5, 0.15];
            let lift = 0.00715;
            [
                vec![
                    left,
                    at(120, add(socket, [0.0, 0.0, 0.08]), pick_left, 1.0),
                    at(170, add(socket, [0.0, 0.0, -0.045]), pick_left, 1.0),
                    at(220, add(socket, [0.0, 0.0, -0.045]), pick_left, 0.0),
                    at(285, add(meet, [-0.1, 0.0, 0.0]), pick_left, 0.0),
                    at(340, add(meet, [-0.05, 0.0, 0.0]), pick_left, 0.0),
                    at(400, add(meet, [-0.05, 0.0, 0.0]), pick_left, 0.0),
                ],
                vec![
                    right,
                    at(120, add(peg, [0.0, 0.0, 0.08]), pick_right, 1.0),
                    at(170, add(peg, [0.0, 0.0, -0.045]), pick_right, 1.0),
                    at(220, add(peg, [0.0, 0.0, -0.045]), pick_right, 0.0),
                    at(285, add(meet, [0.1, 0.0, lift]), pick_right, 0.0),
                    at(340, add(meet, [0.05, 0.0, lift]), pick_right, 0.0),
                    at(400, add(meet, [0.05, 0.0, lift]), pick_right, 0.0),
                ],
            ]
        }
    }
}

fn end_effector_model(task: AlohaTask) -> &'static str {
    match task {
        AlohaTask::TransferCube => "bimanual_viperx_end_effector_transfer_cube.xml",
        AlohaTask::Insertion => "bimanual_viperx_end_effector_insertion.xml",
    }
}

/// A scripted demonstration: the joint-space actions and how their replay ended.
#[derive(Debug, Clone)]
pub struct ScriptedEpisode {
    pub seed: u32,
    /// One 14-D action per control step (see [`super`]).
    pub actions: Vec<[f32; ACTION_DIM]>,
    /// The highest reward stage the joint-space replay reached.
    pub max_reward: u8,
}

impl ScriptedEpisode {
    pub fn success(&self) -> bool {
        self.max_reward == MAX_REWARD
    }
}

/// The joint positions (grippers: the normalised gripper commands) of the end-effector run.
fn record_end_effector_run(task: AlohaTask, seed: u32) -> Result<Vec<[f32; ACTION_DIM]>, SimError> {
    let path = assets::assets_dir()?.join(end_effector_model(task));
    let model = MjModel::from_xml(&path).map_err(|e| SimError::Model(format!("{}: {e}", path.display())))?;
    let model = Arc::new(model);
    let per_step = (CONTROL_DT / model.opt().timestep).round().max(1.0) as usize;
    let mut data: Data = MjData::new(model.clone());
    let objects = task.initial_objects(seed);
    let qpos = data.qpos_mut();
    qpos[..16].copy_from_slice(&START_ARM_POSE);
    for (i, position) in objects.iter().enumerate() {
        let at = 16 + 7 * i;
        qpos[at..at + 3].copy_from_slice(position);
        qpos[at + 3..at + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
    }
    data.forward();
    // The mocap bodies start on the grippers (gym-aloha's hard-coded poses are these).
    let start: [Waypoint; 2] = std::array::from_fn(|arm| {
        let side = ["left", "right"][arm];
        let body = model
            .name_to_id(MjtObjBase::mjOBJ_BODY, &format!("vx300s_{side}/gripper_link"))
            .unwrap_or_else(|| unreachable!("gym-aloha's arms have gripper links"));
        Waypoint {
            t: 0,
            xyz: data.xpos()[body],
            quat: [1.0, 0.0, 0.0, 0.0],
            gripper: 0.0,
        }
    });
    let mut paths = waypoints(task, start, &objects);
    let mut record = Vec::with_capacity(EPISODE_STEPS);
    let mut gripper = [0.0; 2];
    let mut grasp_shift = [[0.0; 3]; 2];
    for t in 0..EPISODE_STEPS {
        // what the arms are at now, with the gripper commands that brought them there
        record.push(joint_action(&data, gripper));
        aim_at_what_is_held(task, t, &data, &mut paths);
        let servoing = task == AlohaTask::Insertion && t > INSERTION_AIM_STEP;
        if servoing {
            servo_insertion(t, &mut data);
        }
        centre_grasps(task, t, &data, &mut grasp_shift);
        for (arm, path) in paths.iter().enumerate() {
            let w = interpolate(path, t);
            if !servoing {
                data.mocap_pos_mut()[arm] = add(w.xyz, grasp_shift[arm]);
                data.mocap_quat_mut()[arm] = w.quat;
            }
            let finger = unnormalize_gripper_position(w.gripper);
            data.ctrl_mut()[2 * arm] = finger;
            data.ctrl_mut()[2 * arm + 1] = -finger;
            gripper[arm] = w.gripper;
        }
        for _ in 0..per_step {
            data.step();
        }
    }
    Ok(record)
}

/// The transfer's receiving gripper re-aimed at where the cube is held, not where the script
/// assumed it would be (privileged state, as scripted experts have).
fn aim_at_what_is_held(task: AlohaTask, t: usize, data: &Data, paths: &mut [Vec<Waypoint>; 2]) {
    if task == AlohaTask::TransferCube && t == HANDOVER_AIM_STEP {
        let held = body_pose(data, "box").0;
        for w in paths[0].iter_mut().filter(|w| w.t > HANDOVER_AIM_STEP + 40) {
            let dx = if w.t >= 360 { -0.1 } else { 0.02 };
            w.xyz = add(held, [dx, 0.0, -0.02]);
        }
    }
}

/// Control steps in which each picking arm's fingers are centred over its part: from the
/// approach above it until the fingers close.
const CENTRE_GRASP_STEPS: std::ops::Range<usize> = 100..200;

/// Moves each picking arm's target (`shift`, added to its waypoints) by a part of the
/// horizontal offset between its fingers' midpoint and its part (privileged state): the
/// waypoints aim the gripper link, which the 60-degree pitch puts beside the fingers, so
/// open-loop grasps close on an edge of the part or miss it.
fn centre_grasps(task: AlohaTask, t: usize, data: &Data, shift: &mut [[f64; 3]; 2]) {
    const GAIN: f64 = 0.2;
    if !CENTRE_GRASP_STEPS.contains(&t) {
        return;
    }
    let parts: &[(usize, &str)] = match task {
        AlohaTask::TransferCube => &[(1, "box")],
        AlohaTask::Insertion => &[(0, "socket"), (1, "peg")],
    };
    for &(arm, part) in parts {
        let side = ["left", "right"][arm];
        let finger = |name: &str| {
            let id = data
                .model()
                .name_to_id(MjtObjBase::mjOBJ_GEOM, &format!("vx300s_{side}/{name}"))
                .unwrap_or_else(|| unreachable!("gym-aloha's grippers have fingers"));
            data.geom_xpos()[id]
        };
        let (a, b) = (
            finger("10_left_gripper_finger"),
            finger("10_right_gripper_finger"),
        );
        let error = sub(body_pose(data, part).0, scale(add(a, b), 0.5));
        for i in 0..2 {
            shift[arm][i] += GAIN * error[i];
        }
    }
}

/// Where the socket is brought, level (its tube along x), for the peg to meet it.
const SOCKET_AT: [f64; 3] = [-0.05, 0.5, 0.15];

/// How far the peg's centre stands out along the socket's axis at step `t`: 20 cm (clear of
/// it) until step 300, then in to 9 cm, where its tip presses on the pin (the peg is 12 cm
/// long, the pin 8 cm, both centred).
fn peg_standoff(t: usize) -> f64 {
    let f = ((t as f64 - 300.0) / 60.0).clamp(0.0, 1.0);
    0.20 + (0.09 - 0.20) * f
}

/// A body's world position and orientation (w, x, y, z).
fn body_pose(data: &Data, body: &str) -> ([f64; 3], [f64; 4]) {
    let id = data
        .model()
        .name_to_id(MjtObjBase::mjOBJ_BODY, body)
        .unwrap_or_else(|| unreachable!("gym-aloha's models have a body `{body}`"));
    (data.xpos()[id], data.xquat()[id])
}

/// The insertion's closing phase, closed loop on the parts' poses (privileged state): in gym-aloha's
/// models under MuJoCo 3 the held parts tilt 20-60 degrees in the grippers (the peg one way,
/// the socket the other), so ACT's open-loop meeting point misses the socket's mouth. Each
/// control step moves each arm's mocap target by a part of its held part's pose error: the
/// socket to [`SOCKET_AT`], level; the peg level onto the socket's axis at [`peg_standoff`].
fn servo_insertion(t: usize, data: &mut Data) {
    const GAIN: f64 = 0.2;
    const MAX_STEP_M: f64 = 0.01;
    const MAX_STEP_DEGREES: f64 = 3.0;
    let along = [1.0, 0.0, 0.0];
    let (socket, socket_quat) = body_pose(data, "socket");
    let (peg, peg_quat) = body_pose(data, "peg");
    let socket_axis = rotate(socket_quat, along);
    let peg_goal = add(socket, scale(socket_axis, peg_standoff(t)));
    // each part's error: where its centre should go, and the swing of its long axis (the parts
    // are symmetric about it, so their twist is left as the grasp has it)
    let errors = [
        (
            sub(SOCKET_AT, socket),
            swing_towards(socket_axis, along, GAIN, MAX_STEP_DEGREES),
        ),
        (
            sub(peg_goal, peg),
            swing_towards(rotate(peg_quat, along), socket_axis, GAIN, MAX_STEP_DEGREES),
        ),
    ];
    for (arm, (position_error, turn)) in errors.into_iter().enumerate() {
        let step = position_error.map(|e| (GAIN * e).clamp(-MAX_STEP_M, MAX_STEP_M));
        data.mocap_pos_mut()[arm] = add(data.mocap_pos()[arm], step);
        let quat = mul(turn, data.mocap_quat()[arm]);
        let n = quat.iter().map(|v| v * v).sum::<f64>().sqrt();
        data.mocap_quat_mut()[arm] = quat.map(|v| v / n);
    }
}

/// Arm joints from the state, grippers as commanded: a joint-space action.
fn joint_action(data: &Data, gripper: [f64; 2]) -> [f32; ACTION_DIM] {
    let q = data.qpos();
    std::array::from_fn(|i| {
        let (arm, j) = (i / 7, i % 7);
        (if j < 6 { q[8 * arm + j] } else { gripper[arm] }) as f32
    })
}

/// The scripted demonstration of `task` on `seed`: recorded on the end-effector model, replayed
/// on `env` (reset to `seed`), which it leaves at the replay's end.
pub fn scripted_episode(env: &mut AlohaEnv, seed: u32) -> Result<ScriptedEpisode, SimError> {
    let actions = record_end_effector_run(env.task(), seed)?;
    env.reset(seed);
    let mut max_reward = 0;
    for action in &actions {
        max_reward = max_reward.max(env.step(action)?.reward);
    }
    Ok(ScriptedEpisode {
        seed,
        actions,
        max_reward,
    })
}
