//! Vector and quaternion math for the skeleton: `(w, x, y, z)` quaternions where `q ⊗ v`
//! rotates `v`, 3×3 matrices, continuous 6D rotations and `qbetween` exactly as HumanML3D.

use serde::{Deserialize, Serialize};

/// A point or direction in metres, Y up.
pub type Vec3 = [f32; 3];

pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub fn scale(a: Vec3, s: f32) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
pub fn dot(a: Vec3, b: Vec3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
pub fn norm(a: Vec3) -> f32 {
    dot(a, a).sqrt()
}
/// Unit vector along `a`; the zero vector stays zero.
pub fn normalize(a: Vec3) -> Vec3 {
    let n = norm(a);
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        a
    }
}
pub fn lerp(a: Vec3, b: Vec3, t: f32) -> Vec3 {
    add(a, scale(sub(b, a), t))
}

/// Unit quaternion `(w, x, y, z)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quat {
    pub w: f32,
    pub x: f32,
    pub y: f32,
    pub z: f32,
}

impl Quat {
    pub const IDENTITY: Quat = Quat { w: 1.0, x: 0.0, y: 0.0, z: 0.0 };

    pub fn new(w: f32, x: f32, y: f32, z: f32) -> Self {
        Quat { w, x, y, z }
    }

    /// Rotation of `angle` radians about the unit `axis`.
    pub fn from_axis_angle(axis: Vec3, angle: f32) -> Self {
        let (s, c) = (angle * 0.5).sin_cos();
        Quat { w: c, x: axis[0] * s, y: axis[1] * s, z: axis[2] * s }
    }

    /// Rotation about the Y axis by `angle` radians.
    pub fn yaw(angle: f32) -> Self {
        Self::from_axis_angle([0.0, 1.0, 0.0], angle)
    }

    pub fn conj(self) -> Self {
        Quat { w: self.w, x: -self.x, y: -self.y, z: -self.z }
    }

    /// Inverse of a unit quaternion.
    pub fn inv(self) -> Self {
        self.conj()
    }

    pub fn dot(self, o: Quat) -> f32 {
        self.w * o.w + self.x * o.x + self.y * o.y + self.z * o.z
    }

    pub fn normalized(self) -> Self {
        let n = self.dot(self).sqrt();
        if n > 0.0 {
            Quat { w: self.w / n, x: self.x / n, y: self.y / n, z: self.z / n }
        } else {
            Self::IDENTITY
        }
    }

    /// Hamilton product `self ⊗ o` (apply `o` first, then `self`). A method rather than `*`: the
    /// rig code reads as chains `parent.mul(local).mul(offset)`.
    #[allow(clippy::should_implement_trait)]
    pub fn mul(self, o: Quat) -> Quat {
        Quat {
            w: self.w * o.w - self.x * o.x - self.y * o.y - self.z * o.z,
            x: self.w * o.x + self.x * o.w + self.y * o.z - self.z * o.y,
            y: self.w * o.y - self.x * o.z + self.y * o.w + self.z * o.x,
            z: self.w * o.z + self.x * o.y - self.y * o.x + self.z * o.w,
        }
    }

    /// `q ⊗ v ⊗ q⁻¹`, in the same operation order as HumanML3D's `qrot`.
    pub fn rotate(self, v: Vec3) -> Vec3 {
        let qv = [self.x, self.y, self.z];
        let uv = cross(qv, v);
        let uuv = cross(qv, uv);
        add(v, scale(add(scale(uv, self.w), uuv), 2.0))
    }

    /// HumanML3D's `qbetween`: the rotation taking direction `a` to direction `b`.
    /// For antiparallel input it picks a perpendicular axis (the original returns NaN).
    pub fn between(a: Vec3, b: Vec3) -> Quat {
        let v = cross(a, b);
        let w = (dot(a, a) * dot(b, b)).sqrt() + dot(a, b);
        let q = Quat { w, x: v[0], y: v[1], z: v[2] };
        let n = q.dot(q).sqrt();
        if n < 1e-12 * (1.0 + dot(a, a) * dot(b, b)).sqrt() || !n.is_finite() {
            // a and b antiparallel (or zero): 180° about any axis perpendicular to a.
            let axis = if a[0].abs() < 0.9 { cross(a, [1.0, 0.0, 0.0]) } else { cross(a, [0.0, 1.0, 0.0]) };
            let axis = normalize(axis);
            return Quat { w: 0.0, x: axis[0], y: axis[1], z: axis[2] };
        }
        q.normalized()
    }

    /// Rotation matrix, row-major `m[row][col]`.
    pub fn to_mat3(self) -> [[f32; 3]; 3] {
        let Quat { w, x, y, z } = self;
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    }

    /// Quaternion of a rotation matrix (row-major), by Shepperd's method.
    pub fn from_mat3(m: [[f32; 3]; 3]) -> Quat {
        let tr = m[0][0] + m[1][1] + m[2][2];
        let q = if tr > 0.0 {
            let s = (tr + 1.0).sqrt() * 2.0;
            Quat { w: 0.25 * s, x: (m[2][1] - m[1][2]) / s, y: (m[0][2] - m[2][0]) / s, z: (m[1][0] - m[0][1]) / s }
        } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
            let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
            Quat { w: (m[2][1] - m[1][2]) / s, x: 0.25 * s, y: (m[0][1] + m[1][0]) / s, z: (m[0][2] + m[2][0]) / s }
        } else if m[1][1] > m[2][2] {
            let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
            Quat { w: (m[0][2] - m[2][0]) / s, x: (m[0][1] + m[1][0]) / s, y: 0.25 * s, z: (m[1][2] + m[2][1]) / s }
        } else {
            let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
            Quat { w: (m[1][0] - m[0][1]) / s, x: (m[0][2] + m[2][0]) / s, y: (m[1][2] + m[2][1]) / s, z: 0.25 * s }
        };
        q.normalized()
    }

    /// Continuous 6D rotation: the first two matrix columns, `(R00, R10, R20, R01, R11, R21)`.
    pub fn to_6d(self) -> [f32; 6] {
        let m = self.to_mat3();
        [m[0][0], m[1][0], m[2][0], m[0][1], m[1][1], m[2][1]]
    }

    /// Spherical interpolation along the shorter arc.
    pub fn slerp(self, o: Quat, t: f32) -> Quat {
        let mut d = self.dot(o);
        let o = if d < 0.0 {
            d = -d;
            Quat { w: -o.w, x: -o.x, y: -o.y, z: -o.z }
        } else {
            o
        };
        if d > 0.9995 {
            return Quat {
                w: self.w + (o.w - self.w) * t,
                x: self.x + (o.x - self.x) * t,
                y: self.y + (o.y - self.y) * t,
                z: self.z + (o.z - self.z) * t,
            }
            .normalized();
        }
        let th = d.clamp(-1.0, 1.0).acos();
        let s = th.sin();
        let a = ((1.0 - t) * th).sin() / s;
        let b = (t * th).sin() / s;
        Quat { w: a * self.w + b * o.w, x: a * self.x + b * o.x, y: a * self.y + b * o.y, z: a * self.z + b * o.z }
    }
}

/// Matrix product of row-major 3×3 matrices.
pub fn mat3_mul(a: [[f32; 3]; 3], b: [[f32; 3]; 3]) -> [[f32; 3]; 3] {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Vec3, b: Vec3, tol: f32) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < tol)
    }

    #[test]
    fn rotate_matches_matrix_and_axis_angle() {
        let q = Quat::from_axis_angle(normalize([0.3, -0.5, 0.8]), 1.1);
        let v = [0.2, 1.5, -0.7];
        let m = q.to_mat3();
        let mv = [dot(m[0], v), dot(m[1], v), dot(m[2], v)];
        assert!(close(q.rotate(v), mv, 1e-6));
        let y = Quat::yaw(std::f32::consts::FRAC_PI_2);
        assert!(close(y.rotate([0.0, 0.0, 1.0]), [1.0, 0.0, 0.0], 1e-6));
    }

    #[test]
    fn between_maps_a_to_b_including_antiparallel() {
        for (a, b) in [
            ([1.0, 0.0, 0.0], [0.0, 0.3, 0.9]),
            ([0.0, 1.0, 0.0], [0.0, -1.0, 0.0]),
            ([0.2, 0.1, -1.0], [-0.2, -0.1, 1.0]),
        ] {
            let q = Quat::between(a, b);
            assert!(close(q.rotate(normalize(a)), normalize(b), 1e-5), "{a:?} -> {b:?}");
        }
    }

    #[test]
    fn mat3_round_trip_and_slerp_ends() {
        let q = Quat::from_axis_angle(normalize([1.0, 2.0, -0.5]), 2.9);
        let r = Quat::from_mat3(q.to_mat3());
        assert!(q.dot(r).abs() > 1.0 - 1e-6);
        let p = Quat::yaw(0.4);
        assert!(p.slerp(q, 0.0).dot(p).abs() > 1.0 - 1e-6);
        assert!(p.slerp(q, 1.0).dot(q).abs() > 1.0 - 1e-6);
        let h = Quat::yaw(0.0).slerp(Quat::yaw(1.0), 0.5);
        assert!(h.dot(Quat::yaw(0.5)).abs() > 1.0 - 1e-6);
    }
}
