//! Rigid poses and unit quaternions (w, x, y, z) for the ALOHA experts.

use crate::vec3::{add, cross, dot, norm, scale};

/// Hamilton product a * b.
pub fn mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// The rotation of `degrees` about the unit `axis`.
pub fn rotation(axis: [f64; 3], degrees: f64) -> [f64; 4] {
    let half = degrees.to_radians() / 2.0;
    [
        half.cos(),
        axis[0] * half.sin(),
        axis[1] * half.sin(),
        axis[2] * half.sin(),
    ]
}

pub fn conjugate(q: [f64; 4]) -> [f64; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

/// `q` scaled to unit length.
pub fn normalized(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    q.map(|v| v / n)
}

/// `v` rotated by the unit quaternion `q`.
pub fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let r = mul(mul(q, [0.0, v[0], v[1], v[2]]), conjugate(q));
    [r[1], r[2], r[3]]
}

/// The rotation that turns the unit vector `from` towards the unit vector `to` by `fraction`
/// of the angle between them, at most `max_degrees`, about their common normal (no twist).
pub fn swing_towards(from: [f64; 3], to: [f64; 3], fraction: f64, max_degrees: f64) -> [f64; 4] {
    let axis = cross(from, to);
    let sin = norm(axis);
    if sin < 1e-12 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let degrees = (sin.atan2(dot(from, to)).to_degrees() * fraction).min(max_degrees);
    rotation(scale(axis, 1.0 / sin), degrees)
}

/// A rigid pose: position and orientation (w, x, y, z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub xyz: [f64; 3],
    pub quat: [f64; 4],
}

impl Pose {
    /// `self`, then `local` expressed in its frame.
    pub fn then(self, local: Pose) -> Pose {
        Pose {
            xyz: add(self.xyz, rotate(self.quat, local.xyz)),
            quat: mul(self.quat, local.quat),
        }
    }

    /// The pose that undoes this one: `p.then(p.inverse())` is the identity.
    pub fn inverse(self) -> Pose {
        let quat = conjugate(self.quat);
        Pose {
            xyz: scale(rotate(quat, self.xyz), -1.0),
            quat,
        }
    }

    /// The rotation vector (axis times angle, rad, world frame) that turns `from`'s orientation
    /// into this pose's, the short way round.
    pub fn rotation_from(self, from: Pose) -> [f64; 3] {
        let mut d = mul(self.quat, conjugate(from.quat));
        if d[0] < 0.0 {
            d = d.map(|v| -v);
        }
        let sin = norm([d[1], d[2], d[3]]);
        if sin < 1e-12 {
            return [0.0; 3];
        }
        let angle = 2.0 * sin.atan2(d[0]);
        scale([d[1], d[2], d[3]], angle / sin)
    }
}
