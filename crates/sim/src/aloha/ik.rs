//! Differential inverse kinematics for the two ViperX arms of gym-aloha's joint-controlled
//! models: the six arm joints that put an arm's gripper link at a pose, by damped least squares
//! on MuJoCo's body Jacobian (kinematics only, on a scratch copy of the model, so the
//! simulation it serves is never touched).

use std::sync::Arc;

use mujoco_rs::prelude::*;

use super::pose::Pose;
use crate::vec3::{scale, sub};
use crate::{Data, SimError};

/// Joints of one arm (the fingers apart).
pub const ARM_JOINT_COUNT: usize = 6;
/// An arm's joints, in qpos order.
pub const ARM_JOINTS: [&str; ARM_JOINT_COUNT] = [
    "waist",
    "shoulder",
    "elbow",
    "forearm_roll",
    "wrist_angle",
    "wrist_rotate",
];

/// Iterations of one solve (warm-started from the last solution, so a few suffice at 50 Hz).
const ITERATIONS: usize = 8;
/// Damping of the least squares (m or rad): keeps steps bounded near singular wrists.
const DAMPING: f64 = 0.05;
/// Weight of the orientation error against the position error (m per rad).
const ROTATION_WEIGHT: f64 = 0.1;

/// One arm's joints in the model.
#[derive(Debug, Clone)]
struct ArmJoints {
    gripper_body: usize,
    qpos: [usize; 6],
    dof: [usize; 6],
    range: [[f64; 2]; 6],
}

/// The arms' inverse kinematics on a private copy of the model.
pub struct ArmIk {
    scratch: Data,
    arms: [ArmJoints; 2],
}

impl ArmIk {
    pub fn new(model: &MjModel) -> Result<Self, SimError> {
        let arms = [0, 1].map(|arm| {
            let side = ["left", "right"][arm];
            let joint = |name: &str| {
                model
                    .name_to_id(MjtObjBase::mjOBJ_JOINT, &format!("vx300s_{side}/{name}"))
                    .ok_or_else(|| SimError::Model(format!("no joint `vx300s_{side}/{name}`")))
            };
            let ids: Vec<usize> = ARM_JOINTS.iter().map(|j| joint(j)).collect::<Result<_, _>>()?;
            let gripper_body = model
                .name_to_id(MjtObjBase::mjOBJ_BODY, &format!("vx300s_{side}/gripper_link"))
                .ok_or_else(|| SimError::Model(format!("no body `vx300s_{side}/gripper_link`")))?;
            Ok::<_, SimError>(ArmJoints {
                gripper_body,
                qpos: std::array::from_fn(|i| model.jnt_qposadr()[ids[i]] as usize),
                dof: std::array::from_fn(|i| model.jnt_dofadr()[ids[i]] as usize),
                range: std::array::from_fn(|i| model.jnt_range()[ids[i]]),
            })
        });
        let [left, right] = arms;
        Ok(Self {
            scratch: MjData::new(Arc::new(model.clone())),
            arms: [left?, right?],
        })
    }

    /// The pose of `arm`'s gripper link in `data`.
    pub fn gripper(&self, data: &Data, arm: usize) -> Pose {
        let body = self.arms[arm].gripper_body;
        Pose {
            xyz: data.xpos()[body],
            quat: data.xquat()[body],
        }
    }

    /// The arm joints of `arm` in the state `qpos`.
    pub fn joints(&self, arm: usize, qpos: &[f64]) -> [f64; 6] {
        self.arms[arm].qpos.map(|i| qpos[i])
    }

    /// The joints that bring each arm's gripper link to `targets`, starting from `guess` (the
    /// rest of the state from `qpos`); within the joints' ranges.
    pub fn solve(&mut self, qpos: &[f64], targets: [Pose; 2], guess: [[f64; 6]; 2]) -> [[f64; 6]; 2] {
        self.scratch.qpos_mut().copy_from_slice(qpos);
        let mut q = guess;
        for _ in 0..ITERATIONS {
            for (arm, joints) in self.arms.iter().enumerate() {
                for j in 0..6 {
                    self.scratch.qpos_mut()[joints.qpos[j]] = q[arm][j];
                }
            }
            self.scratch.kinematics();
            self.scratch.com_pos();
            for (arm, joints) in self.arms.iter().enumerate() {
                let body = joints.gripper_body;
                let now = Pose {
                    xyz: self.scratch.xpos()[body],
                    quat: self.scratch.xquat()[body],
                };
                let error = pose_error(now, targets[arm]);
                let (jacp, jacr) = self.scratch.jac_body(true, true, body);
                let nv = jacp.len() / 3;
                // rows: 3 position, 3 weighted rotation; columns: the arm's 6 dofs
                let jac: [[f64; 6]; 6] = std::array::from_fn(|r| {
                    std::array::from_fn(|c| {
                        let dof = joints.dof[c];
                        if r < 3 {
                            jacp[r * nv + dof]
                        } else {
                            ROTATION_WEIGHT * jacr[(r - 3) * nv + dof]
                        }
                    })
                });
                let step = damped_least_squares(&jac, &error, &q[arm]);
                for j in 0..6 {
                    let [lo, hi] = joints.range[j];
                    q[arm][j] = (q[arm][j] + step[j]).clamp(lo, hi);
                }
            }
        }
        q
    }
}

/// (position error, weighted rotation vector) that moves `now` to `target`, world frame.
fn pose_error(now: Pose, target: Pose) -> [f64; 6] {
    let p = sub(target.xyz, now.xyz);
    let r = scale(target.rotation_from(now), ROTATION_WEIGHT);
    [p[0], p[1], p[2], r[0], r[1], r[2]]
}

/// The joints the solver leans towards where the pose leaves them free (at a straight wrist,
/// forearm roll and wrist rotation turn about one axis): both rolls at zero, as the arms start.
const REST_WEIGHT: [f64; 6] = [0.0, 0.0, 0.0, 0.02, 0.0, 0.02];

/// dq minimising |J dq - e|^2 + damping^2 |dq|^2 + sum_j (w_j (q_j + dq_j))^2:
/// (J^T J + damping^2 I + W^2) dq = J^T e - W^2 q.
fn damped_least_squares(jac: &[[f64; 6]; 6], error: &[f64; 6], q: &[f64; 6]) -> [f64; 6] {
    let mut a = [[0.0; 6]; 6];
    let mut b = [0.0; 6];
    for r in 0..6 {
        for c in 0..6 {
            a[r][c] = (0..6).map(|k| jac[k][r] * jac[k][c]).sum::<f64>();
        }
        let w2 = REST_WEIGHT[r] * REST_WEIGHT[r];
        a[r][r] += DAMPING * DAMPING + w2;
        b[r] = (0..6).map(|k| jac[k][r] * error[k]).sum::<f64>() - w2 * q[r];
    }
    solve_spd(a, b)
}

/// Solves a x = b for a symmetric positive definite 6x6 `a` (Cholesky).
fn solve_spd(a: [[f64; 6]; 6], b: [f64; 6]) -> [f64; 6] {
    let mut l = [[0.0; 6]; 6];
    for i in 0..6 {
        for j in 0..=i {
            let s: f64 = a[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            l[i][j] = if i == j { s.max(1e-18).sqrt() } else { s / l[j][j] };
        }
    }
    let mut y = [0.0; 6];
    for i in 0..6 {
        y[i] = (b[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
    }
    let mut x = [0.0; 6];
    for i in (0..6).rev() {
        x[i] = (y[i] - (i + 1..6).map(|k| l[k][i] * x[k]).sum::<f64>()) / l[i][i];
    }
    x
}
