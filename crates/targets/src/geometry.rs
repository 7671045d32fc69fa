//! Camera geometry of the frames: poses, rays and their meeting points.

use serde::{Deserialize, Serialize};
use types::CameraModel;

/// A 3-vector.
pub type V3 = [f64; 3];

/// `a − b`.
pub(crate) fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
/// `a · b`.
pub(crate) fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
/// `|a|`.
pub(crate) fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
/// `p + s·d`.
pub(crate) fn axpy(p: V3, s: f64, d: V3) -> V3 {
    [p[0] + s * d[0], p[1] + s * d[1], p[2] + s * d[2]]
}

/// Where a frame was taken: the vehicle's position ({W}, north–east–down, m) and attitude (ZYX Euler
/// angles, rad). The navigation gives no roll or pitch (the survey vehicle is passively stable: tenths of
/// a degree, a degree or so when it manoeuvres), so they are zero unless known (the simulator's truth) or
/// estimated ([`refine_poses`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FramePose {
    /// Dive-clock time, s.
    pub time: f64,
    /// Vehicle origin, [north, east, down] m.
    pub position: V3,
    /// Heading, rad.
    pub yaw: f64,
    /// Pitch, rad.
    #[serde(default)]
    pub pitch: f64,
    /// Roll, rad.
    #[serde(default)]
    pub roll: f64,
}

/// Rotation {V} → {W}, R = Rz(yaw) · Ry(pitch) · Rx(roll), row-major ([`types::geometry`]'s
/// convention, the one the simulator renders with and the mosaic inverts).
fn rotation(yaw: f64, pitch: f64, roll: f64) -> [[f64; 3]; 3] {
    let r = types::geometry::vehicle_rotation(roll, pitch, yaw);
    std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)]))
}

/// `r · v`.
pub(crate) fn mul(r: &[[f64; 3]; 3], v: V3) -> V3 {
    [dot(r[0], v), dot(r[1], v), dot(r[2], v)]
}

/// `rᵀ · v`.
fn mul_t(r: &[[f64; 3]; 3], v: V3) -> V3 {
    std::array::from_fn(|c| r[0][c] * v[0] + r[1][c] * v[1] + r[2][c] * v[2])
}

impl FramePose {
    /// A level pose (no roll or pitch).
    pub fn level(time: f64, position: V3, yaw: f64) -> Self {
        Self {
            time,
            position,
            yaw,
            pitch: 0.0,
            roll: 0.0,
        }
    }

    /// The rotation {V} → {W}, row-major.
    pub(crate) fn rot(&self) -> [[f64; 3]; 3] {
        rotation(self.yaw, self.pitch, self.roll)
    }

    /// The camera's centre in {W}.
    pub fn camera_centre(&self, camera: &CameraModel) -> V3 {
        let o = mul(&self.rot(), camera.offset_m);
        [
            self.position[0] + o[0],
            self.position[1] + o[1],
            self.position[2] + o[2],
        ]
    }

    /// Direction in {W} of the ray through the normalised image point (xn, yn): camera x is {V}'s +y
    /// (starboard), camera y is {V}'s −x (aft), camera z is {V}'s +z (down).
    pub fn ray(&self, xn: f64, yn: f64) -> V3 {
        let d = mul(&self.rot(), [-yn, xn, 1.0]);
        let n = norm(d);
        [d[0] / n, d[1] / n, d[2] / n]
    }

    /// The normalised image point of a {W} point, `None` behind the camera.
    pub fn project(&self, camera: &CameraModel, p: V3) -> Option<(f64, f64)> {
        let v = mul_t(&self.rot(), sub(p, self.camera_centre(camera)));
        // {V} → camera.
        (v[2] > 1e-9).then(|| (v[1] / v[2], -v[0] / v[2]))
    }
}

/// Least-squares meeting point of rays (centre, unit direction): Σ (I − d dᵀ)(P − C) = 0.
pub(crate) fn meet(rays: &[(V3, V3)]) -> Option<V3> {
    let mut a = [[0.0f64; 3]; 3];
    let mut b = [0.0f64; 3];
    for (c, d) in rays {
        for i in 0..3 {
            for j in 0..3 {
                let m = f64::from(u8::from(i == j)) - d[i] * d[j];
                a[i][j] += m;
                b[i] += m * c[j];
            }
        }
    }
    solve3(a, b)
}

/// `a⁻¹ b` by Cramer's rule, `None` when `a` is singular.
fn solve3(a: [[f64; 3]; 3], b: V3) -> Option<V3> {
    let det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
    if det.abs() < 1e-12 {
        return None;
    }
    let col = |k: usize| -> f64 {
        let mut m = a;
        for (r, row) in m.iter_mut().enumerate() {
            row[k] = b[r];
        }
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    Some([col(0) / det, col(1) / det, col(2) / det])
}

/// Distance of point `p` from the ray (c, d), and its range along it.
pub(crate) fn ray_distance(p: V3, c: V3, d: V3) -> (f64, f64) {
    let v = sub(p, c);
    let s = dot(v, d);
    (norm(axpy(v, -s, d)), s)
}

/// Closest approach of two rays: (distance, range along the first, range along the second).
pub(crate) fn closest(c1: V3, d1: V3, c2: V3, d2: V3) -> Option<(f64, f64, f64)> {
    let w = sub(c1, c2);
    let b = dot(d1, d2);
    let den = 1.0 - b * b;
    if den < 1e-9 {
        return None;
    }
    let (d, e) = (dot(d1, w), dot(d2, w));
    let s = (b * e - d) / den;
    let t = (e - b * d) / den;
    let p1 = axpy(c1, s, d1);
    let p2 = axpy(c2, t, d2);
    Some((norm(sub(p1, p2)), s, t))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rays_and_projection_agree() {
        let cam = CameraModel::ictineu_downward();
        let pose = FramePose {
            time: 0.0,
            position: [1.0, 2.0, 20.0],
            yaw: 0.7,
            pitch: 0.02,
            roll: -0.03,
        };
        let p = [1.1, 2.05, 20.6];
        let (xn, yn) = pose.project(&cam, p).unwrap();
        let c = pose.camera_centre(&cam);
        let (d, s) = ray_distance(p, c, pose.ray(xn, yn));
        assert!(d < 1e-12 && s > 0.0, "{d} {s}");
    }
}
