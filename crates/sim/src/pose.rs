//! End-effector poses and the action/proprio vector layout shared by every task.
//!
//! Layout (10 numbers, actions and state alike): position (3, metres, world), rotation 6D (6: the
//! first two rows of the rotation matrix, pytorch3d's `matrix_to_rotation_6d`, as Diffusion Policy
//! uses), gripper (1: opening between the fingers in metres; commanded in actions, measured in
//! the state).

use crate::vec3::{Vec3, cross, dot, normalize, scale, sub};

pub const POSE_DIM: usize = 10;
/// Names of the 10 dimensions, for dataset metadata.
pub const POSE_NAMES: [&str; POSE_DIM] = ["x", "y", "z", "r11", "r12", "r13", "r21", "r22", "r23", "gripper"];
/// The gripper's widest opening (two fingers of 4 cm travel).
pub const MAX_OPENING: f64 = 0.08;

/// Row-major 3x3 rotation.
pub type Mat3 = [[f64; 3]; 3];

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub position: Vec3,
    pub rotation: Mat3,
    /// Finger opening in metres, 0..=MAX_OPENING.
    pub gripper: f64,
}

pub const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

impl Pose {
    pub fn to_vector(&self) -> [f32; POSE_DIM] {
        let r = &self.rotation;
        let p = self.position;
        [
            p[0],
            p[1],
            p[2],
            r[0][0],
            r[0][1],
            r[0][2],
            r[1][0],
            r[1][1],
            r[1][2],
            self.gripper,
        ]
        .map(|v| v as f32)
    }

    /// Gram-Schmidt on the two rows, as pytorch3d's `rotation_6d_to_matrix`.
    pub fn from_vector(v: &[f32]) -> Self {
        let v: Vec<f64> = v.iter().map(|&x| f64::from(x)).collect();
        let a1 = [v[3], v[4], v[5]];
        let a2 = [v[6], v[7], v[8]];
        let b1 = normalize(a1);
        let b2 = normalize(sub(a2, scale(b1, dot(b1, a2))));
        let b3 = cross(b1, b2);
        Self {
            position: [v[0], v[1], v[2]],
            rotation: [b1, b2, b3],
            gripper: v[9].clamp(0.0, MAX_OPENING),
        }
    }

    /// MuJoCo quaternion (w, x, y, z) of the rotation.
    pub fn quaternion(&self) -> [f64; 4] {
        matrix_to_quaternion(&self.rotation)
    }
}

pub fn matrix_to_quaternion(m: &Mat3) -> [f64; 4] {
    let trace = m[0][0] + m[1][1] + m[2][2];
    let q = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][2] - m[2][0]) / s,
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[1][0] - m[0][1]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
        ]
    };
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    q.map(|x| x / n)
}

/// MuJoCo's row-major `xmat` (9) as a matrix.
pub fn matrix_from_xmat(x: &[f64]) -> Mat3 {
    [[x[0], x[1], x[2]], [x[3], x[4], x[5]], [x[6], x[7], x[8]]]
}

/// Rotation about world z by `angle` radians.
pub fn yaw(angle: f64) -> Mat3 {
    let (s, c) = angle.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_round_trip_and_quaternion() {
        let pose = Pose {
            position: [0.1, -0.2, 0.3],
            rotation: yaw(0.7),
            gripper: 0.05,
        };
        let back = Pose::from_vector(&pose.to_vector());
        for i in 0..3 {
            for j in 0..3 {
                assert!((back.rotation[i][j] - pose.rotation[i][j]).abs() < 1e-6);
            }
        }
        let q = pose.quaternion();
        assert!((q[0] - (0.35f64).cos()).abs() < 1e-9 && (q[3] - (0.35f64).sin()).abs() < 1e-9);
    }
}
