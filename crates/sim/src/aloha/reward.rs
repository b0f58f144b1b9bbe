//! gym-aloha's reward stages (0-4), from the contact pairs of the current state, as its
//! `get_reward` writes them: ordered (geom1, geom2) pairs by name, MuJoCo's own order.

use std::collections::HashSet;

use mujoco_rs::prelude::*;

use super::AlohaTask;
use crate::{Data, SimError};

const LEFT_FINGER: &str = "vx300s_left/10_left_gripper_finger";
const RIGHT_FINGER: &str = "vx300s_right/10_right_gripper_finger";
const SOCKET: [&str; 4] = ["socket-1", "socket-2", "socket-3", "socket-4"];

/// The geoms the stages name, by id.
#[derive(Debug, Clone)]
pub struct RewardGeoms {
    table: usize,
    left_finger: usize,
    right_finger: usize,
    /// transfer-cube: the box; insertion: the peg.
    object: usize,
    /// insertion only: the socket's four walls and its pin.
    socket: Vec<usize>,
    pin: Option<usize>,
}

impl RewardGeoms {
    pub fn find(model: &MjModel, task: AlohaTask) -> Result<Self, SimError> {
        let id = |name: &str| {
            model
                .name_to_id(MjtObjBase::mjOBJ_GEOM, name)
                .ok_or_else(|| SimError::Model(format!("{}: no geom named `{name}`", task.name())))
        };
        Ok(match task {
            AlohaTask::TransferCube => Self {
                table: id("table")?,
                left_finger: id(LEFT_FINGER)?,
                right_finger: id(RIGHT_FINGER)?,
                object: id("red_box")?,
                socket: Vec::new(),
                pin: None,
            },
            AlohaTask::Insertion => Self {
                table: id("table")?,
                left_finger: id(LEFT_FINGER)?,
                right_finger: id(RIGHT_FINGER)?,
                object: id("red_peg")?,
                socket: SOCKET.iter().map(|name| id(name)).collect::<Result<_, _>>()?,
                pin: Some(id("pin")?),
            },
        })
    }

    /// The stage of the state in `data` (its contacts as the last step or forward found them).
    pub fn stage(&self, data: &Data) -> u8 {
        let pairs: HashSet<(usize, usize)> = data
            .contact()
            .iter()
            .map(|c| (c.geom[0] as usize, c.geom[1] as usize))
            .collect();
        let touching = |a: usize, b: usize| pairs.contains(&(a, b));
        match self.pin {
            None => {
                let (right, left) = (
                    touching(self.object, self.right_finger),
                    touching(self.object, self.left_finger),
                );
                let on_table = touching(self.object, self.table);
                if left && !on_table {
                    4 // transferred
                } else if left {
                    3 // transfer attempted
                } else if right && !on_table {
                    2 // lifted
                } else {
                    u8::from(right)
                }
            }
            Some(pin) => {
                let right = touching(self.object, self.right_finger);
                let left = self.socket.iter().any(|&s| touching(s, self.left_finger));
                let peg_on_table = touching(self.object, self.table);
                let socket_on_table = self.socket.iter().any(|&s| touching(s, self.table));
                let peg_in_socket = self.socket.iter().any(|&s| touching(self.object, s));
                let lifted = !peg_on_table && !socket_on_table;
                if touching(self.object, pin) {
                    4 // inserted
                } else if peg_in_socket && lifted {
                    3
                } else if left && right && lifted {
                    2 // both grasped
                } else {
                    u8::from(left && right)
                }
            }
        }
    }
}
