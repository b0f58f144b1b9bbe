//! Camera poses read from the simulation, as the calibration the point-cloud code of
//! [`sp_data::point_cloud`] takes.

use mujoco_rs::prelude::MjtObjBase;

use crate::rig::CameraPose;
use crate::{Data, SimError};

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
