//! Scripted experts for the ALOHA tasks, made as ACT made its demonstrations: timed
//! end-effector waypoints (position, orientation, gripper) for each arm, from ACT's scripted
//! policies for these tasks (Zhao et al. 2023, `scripted_policy.py`: the right arm picks, the
//! arms meet above the table's centre; times in 50 Hz control steps, offsets in metres), run
//! closed loop on the joint-controlled model ([`super::AlohaEnv`]) that the policies act in, so
//! the recorded actions are the ones that did the task.
//!
//! ACT's waypoints are poses of the mocap bodies of gym-aloha's end-effector model, which drag
//! the grippers through soft welds; under MuJoCo 3.17 those welds let the grippers lag their
//! targets by 1-3 cm and 6-30 degrees while the arms carry a part, which tilted the parts into
//! each other (users report ACT's scripts failing under MuJoCo 3, tonyzhaozh/act#37 and #45).
//! Ours instead: each waypoint through the weld's offset ([`weld_relposes`]) is a pose of the
//! gripper link, the arm joints that reach it come from inverse kinematics ([`ArmIk`]), and an
//! integral term on each joint's tracking error takes up the sag of the soft wrist actuators.
//! Beyond ACT, closed loop on privileged state as scripted experts may be: the insertion's
//! closing phase servos the parts' poses ([`servo_insertion`]), and its grasps go 1.5 cm
//! deeper than ACT's. An episode counts as an expert demonstration only when it reaches the
//! task's last reward stage.

use mujoco_rs::prelude::*;

use super::ik::{ARM_JOINT_COUNT, ArmIk};
use super::pose::{Pose, mul, normalized, rotate, rotation, swing_towards};
use super::{ACTION_DIM, AlohaEnv, AlohaTask, MAX_REWARD, assets};
use crate::vec3::{add, scale, sub};
use crate::{Data, SimError};

/// When the insertion's arms, both parts lifted, hand over to [`servo_insertion`].
const INSERTION_AIM_STEP: usize = 240;

/// Per control step, the gain of each joint target's integral of its tracking error (the
/// models' wrist actuators are soft, kp 10-50, and sag under the arm's weight), and the
/// integral's bound (rad).
const INTEGRAL_GAIN: f64 = 0.1;
const INTEGRAL_LIMIT: f64 = 0.5;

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

/// (left, right) waypoints for `task` from the arms' start poses and the objects' positions;
/// the orientations are ACT's, relative to the mocap bodies' identity.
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
            let pick = rotation([0.0, 1.0, 0.0], -60.0);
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
                    at(130, add(cube, [0.0, 0.0, -0.015]), pick, 1.0),
                    at(170, add(cube, [0.0, 0.0, -0.015]), pick, 0.0),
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
            let pick_right = rotation([0.0, 1.0, 0.0], -60.0);
            let pick_left = rotation([0.0, 1.0, 0.0], 60.0);
            let meet = [0.0, 0.5, 0.15];
            let lift = 0.00715;
            // 1.5 cm deeper than ACT's -0.015: the shallower grasp lets the peg turn as the
            // servo brings it in
            let depth = -0.03;
            [
                vec![
                    left,
                    at(120, add(socket, [0.0, 0.0, 0.08]), pick_left, 1.0),
                    at(170, add(socket, [0.0, 0.0, depth]), pick_left, 1.0),
                    at(220, add(socket, [0.0, 0.0, depth]), pick_left, 0.0),
                    at(285, add(meet, [-0.1, 0.0, 0.0]), pick_left, 0.0),
                    at(340, add(meet, [-0.05, 0.0, 0.0]), pick_left, 0.0),
                    at(400, add(meet, [-0.05, 0.0, 0.0]), pick_left, 0.0),
                ],
                vec![
                    right,
                    at(120, add(peg, [0.0, 0.0, 0.08]), pick_right, 1.0),
                    at(170, add(peg, [0.0, 0.0, depth]), pick_right, 1.0),
                    at(220, add(peg, [0.0, 0.0, depth]), pick_right, 0.0),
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

/// A scripted demonstration: the joint-space actions the expert sent and how the episode ended.
#[derive(Debug, Clone)]
pub struct ScriptedEpisode {
    pub seed: u32,
    /// One 14-D action per control step (see [`super`]).
    pub actions: Vec<[f32; ACTION_DIM]>,
    /// The highest reward stage the episode reached.
    pub max_reward: u8,
}

impl ScriptedEpisode {
    pub fn success(&self) -> bool {
        self.max_reward == MAX_REWARD
    }
}

/// Each arm's gripper link in its mocap body's frame, as the end-effector model's welds hold
/// them (their `relpose`): ACT's waypoints are mocap poses. Read from the model file once per
/// task and process.
fn weld_relposes(task: AlohaTask) -> Result<[Pose; 2], SimError> {
    static READ: [std::sync::OnceLock<Result<[Pose; 2], String>>; 2] =
        [std::sync::OnceLock::new(), std::sync::OnceLock::new()];
    let slot = &READ[AlohaTask::ALL.iter().position(|&t| t == task).unwrap_or(0)];
    slot.get_or_init(|| read_weld_relposes(task).map_err(|e| e.to_string()))
        .clone()
        .map_err(SimError::Model)
}

fn read_weld_relposes(task: AlohaTask) -> Result<[Pose; 2], SimError> {
    let path = assets::assets_dir()?.join(end_effector_model(task));
    let model = MjModel::from_xml(&path).map_err(|e| SimError::Model(format!("{}: {e}", path.display())))?;
    if model.eq_data().len() < 2 {
        return Err(SimError::Model(format!(
            "{}: expected a weld per arm",
            path.display()
        )));
    }
    Ok(std::array::from_fn(|arm| {
        let e = model.eq_data()[arm];
        Pose {
            xyz: [e[3], e[4], e[5]],
            quat: [e[6], e[7], e[8], e[9]],
        }
    }))
}

/// The scripted expert of one episode.
struct Expert {
    task: AlohaTask,
    ik: ArmIk,
    welds: [Pose; 2],
    paths: [Vec<Waypoint>; 2],
    /// The insertion's mocap-space targets once [`servo_insertion`] has taken over.
    servo: Option<[Pose; 2]>,
    /// The last inverse-kinematics solution per arm, the next one's start.
    joints: [[f64; ARM_JOINT_COUNT]; 2],
    integral: [[f64; ARM_JOINT_COUNT]; 2],
}

impl Expert {
    /// The expert for `env` just reset to `seed`.
    fn new(env: &AlohaEnv, seed: u32) -> Result<Self, SimError> {
        let task = env.task();
        let data = env.data();
        let ik = ArmIk::new(data.model())?;
        let welds = weld_relposes(task)?;
        // the first waypoint: where the arms are, as mocap poses
        let start: [Waypoint; 2] = std::array::from_fn(|arm| {
            let mocap = ik.gripper(data, arm).then(welds[arm].inverse());
            Waypoint {
                t: 0,
                xyz: mocap.xyz,
                quat: mocap.quat,
                gripper: 0.0,
            }
        });
        Ok(Self {
            task,
            paths: waypoints(task, start, &task.initial_objects(seed)),
            joints: [0, 1].map(|arm| ik.joints(arm, data.qpos())),
            ik,
            welds,
            servo: None,
            integral: [[0.0; ARM_JOINT_COUNT]; 2],
        })
    }

    /// The action at control step `t` in the state `data`.
    fn act(&mut self, t: usize, data: &Data) -> [f32; ACTION_DIM] {
        let planned: [Waypoint; 2] = [0, 1].map(|arm| interpolate(&self.paths[arm], t));
        let mut targets = planned.map(|w| Pose {
            xyz: w.xyz,
            quat: w.quat,
        });
        if self.task == AlohaTask::Insertion && t > INSERTION_AIM_STEP {
            let servo = self.servo.get_or_insert(targets);
            servo_insertion(t, data, servo);
            targets = *servo;
        }
        let grippers = [0, 1].map(|arm| targets[arm].then(self.welds[arm]));
        self.joints = self.ik.solve(data.qpos(), grippers, self.joints);
        let mut action = [0.0; ACTION_DIM];
        for arm in 0..2 {
            let now = self.ik.joints(arm, data.qpos());
            for j in 0..ARM_JOINT_COUNT {
                let integral = &mut self.integral[arm][j];
                let error = self.joints[arm][j] - now[j];
                *integral = (*integral + INTEGRAL_GAIN * error).clamp(-INTEGRAL_LIMIT, INTEGRAL_LIMIT);
                action[7 * arm + j] = (self.joints[arm][j] + *integral) as f32;
            }
            action[7 * arm + 6] = planned[arm].gripper as f32;
        }
        action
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

/// The insertion's closing phase, closed loop on the parts' poses (privileged state): ACT's
/// open-loop meeting point leaves the peg beside the socket's mouth on about one seed in five
/// (its waypoints alone insert on 32 of seeds 100-139). Each control step moves each arm's
/// mocap target by a part of its held part's pose error: the socket to [`SOCKET_AT`], level;
/// the peg level onto the socket's axis at [`peg_standoff`].
fn servo_insertion(t: usize, data: &Data, targets: &mut [Pose; 2]) {
    const GAIN: f64 = 0.05;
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
        targets[arm] = Pose {
            xyz: add(targets[arm].xyz, step),
            quat: normalized(mul(turn, targets[arm].quat)),
        };
    }
}

/// The scripted demonstration of `env`'s task on `seed`: `env` reset to `seed` and driven by
/// the expert for an episode, which it leaves at the episode's end.
pub fn scripted_episode(env: &mut AlohaEnv, seed: u32) -> Result<ScriptedEpisode, SimError> {
    env.reset(seed);
    let mut expert = Expert::new(env, seed)?;
    let mut actions = Vec::with_capacity(EPISODE_STEPS);
    let mut max_reward = 0;
    for t in 0..EPISODE_STEPS {
        let action = expert.act(t, env.data());
        max_reward = max_reward.max(env.step(&action)?.reward);
        actions.push(action);
    }
    Ok(ScriptedEpisode {
        seed,
        actions,
        max_reward,
    })
}
