//! The scripted grasp-and-carry sequence the pick experts share (pick-place, insert, hang):
//! above the object, down to the grasp, settle, close, lift, over the goal, lower, open. Each
//! task supplies where those are; the sequence and its timing live here.

use super::step_toward;
use crate::pose::Pose;
use crate::vec3::{Vec3, norm, sub};

/// The stages of the pick tasks: the object off where it rested, then over its goal while off it
/// (the bin, the peg's axis, the slot), then placed.
pub(super) const PICK_STAGES: &[&str] = &["lifted", "over the goal", "success"];

/// Metres above its resting height at which an object counts as lifted.
const LIFTED_M: f64 = 0.01;

/// The [`PICK_STAGES`] stage of a state: the object's centre at `z` (it rested at `rest_z`),
/// whether it is over its goal, and the task's success.
pub(super) fn pick_stage(z: f64, rest_z: f64, over_goal: bool, success: bool) -> usize {
    let lifted = z > rest_z + LIFTED_M;
    if success {
        3
    } else if lifted && over_goal {
        2
    } else {
        usize::from(lifted)
    }
}

/// Height the gripper carries objects at (metres; a hung ring's bottom then clears the tallest peg).
pub(super) const CARRY_Z: f64 = 0.2;
/// Steps the fingers take to close, and to open, before the script moves on.
const CLOSE_STEPS: usize = 5;
const OPEN_STEPS: usize = 4;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum PickPhase {
    Above,
    Descend,
    /// Open, at rest around the object, so the fingers do not close while the hand still moves.
    Settle(usize),
    Close(usize),
    Lift,
    OverGoal,
    Lower,
    Open(usize),
    Done,
}

/// Where the phases move the gripper's origin (lifting goes straight up to CARRY_Z).
#[derive(Debug, Clone, Copy)]
pub(super) struct PickTargets {
    pub above: Vec3,
    pub grasp: Vec3,
    /// Above the goal at CARRY_Z.
    pub over_goal: Vec3,
    pub release: Vec3,
}

/// How a task runs the sequence.
#[derive(Debug, Clone, Copy)]
pub(super) struct PickScript {
    /// Steps at rest before closing (0: close on arrival).
    pub settle_steps: usize,
    /// Distance to a phase's target that counts as arrived (metres).
    pub tolerance: f64,
    /// Most metres the gripper moves per step.
    pub speed: f64,
    /// Finger opening (metres) until the grasp, and from the release on.
    pub grasp_opening: f64,
    pub release_opening: f64,
}

impl PickPhase {
    fn target(self, targets: &PickTargets, last: Vec3) -> Vec3 {
        match self {
            Self::Above => targets.above,
            Self::Descend | Self::Settle(_) | Self::Close(_) => targets.grasp,
            Self::Lift => [last[0], last[1], CARRY_Z],
            Self::OverGoal => targets.over_goal,
            Self::Lower | Self::Open(_) | Self::Done => targets.release,
        }
    }

    fn next(self, arrived: bool, settle_steps: usize) -> Self {
        match self {
            Self::Above if arrived => Self::Descend,
            Self::Descend if arrived && settle_steps > 0 => Self::Settle(0),
            Self::Descend if arrived => Self::Close(0),
            Self::Settle(n) if n + 1 >= settle_steps => Self::Close(0),
            Self::Settle(n) => Self::Settle(n + 1),
            Self::Close(n) if n + 1 >= CLOSE_STEPS => Self::Lift,
            Self::Close(n) => Self::Close(n + 1),
            Self::Lift if arrived => Self::OverGoal,
            Self::OverGoal if arrived => Self::Lower,
            Self::Lower if arrived => Self::Open(0),
            Self::Open(n) if n + 1 >= OPEN_STEPS => Self::Done,
            Self::Open(n) => Self::Open(n + 1),
            phase => phase,
        }
    }

    /// Whether the fingers are closed on the object.
    fn holding(self) -> bool {
        matches!(self, Self::Close(_) | Self::Lift | Self::OverGoal | Self::Lower)
    }
}

impl PickScript {
    /// One step from `phase` with the gripper at `last`: the next command (toward the phase's
    /// target, fingers as the phase after the step wants them); `phase` moves on.
    pub(super) fn step(self, phase: &mut PickPhase, targets: &PickTargets, last: &Pose) -> Pose {
        let target = phase.target(targets, last.position);
        let position = step_toward(last.position, target, self.speed);
        let arrived = norm(sub(position, target)) < self.tolerance;
        *phase = phase.next(arrived, self.settle_steps);
        let gripper = match *phase {
            p if p.holding() => 0.0,
            PickPhase::Open(_) | PickPhase::Done => self.release_opening,
            _ => self.grasp_opening,
        };
        Pose {
            position,
            gripper,
            ..*last
        }
    }
}
