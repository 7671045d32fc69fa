//! The adjustment's camera model: a vehicle's six parameters to its camera, and the projection of a
//! point into it (undistorted pixels: the observations are undistorted once, before the adjustment).

use super::M23;
use crate::pose::{camera_to_vehicle, vehicle_rotation};
use nalgebra::{Matrix3, Vector3, Vector6};

/// One camera's centre and rotation (camera → {W}) from its 6 parameters.
pub(super) fn camera_of(q: &Vector6<f64>, offset: &Vector3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let r_wv = vehicle_rotation(q[3], q[4], q[5]);
    (
        Vector3::new(q[0], q[1], q[2]) + r_wv * offset,
        r_wv * camera_to_vehicle(),
    )
}

/// Camera coordinates of `x`, or None behind the camera.
pub(super) fn to_camera(c: &Vector3<f64>, r: &Matrix3<f64>, x: &Vector3<f64>) -> Option<Vector3<f64>> {
    let xc = r.transpose() * (x - c);
    (xc.z > 1e-6).then_some(xc)
}

pub(super) fn pixel(k: &Matrix3<f64>, xc: &Vector3<f64>) -> [f64; 2] {
    [
        k[(0, 0)] * xc.x / xc.z + k[(0, 2)],
        k[(1, 1)] * xc.y / xc.z + k[(1, 2)],
    ]
}

/// The intrinsics the adjustment may estimate (self-calibration), on top of the input's camera matrix
/// K₀: one focal-length scale `s` shared by every image (f = s·f₀, the principal point held) and the
/// radial k1, k2 of the normalised point: pixel = c + s·f₀·x_n·(1 + k1 r² + k2 r⁴).
///
/// The observations are the input's undistorted pixels, so k1, k2 are the distortion left in them:
/// the lens's own when the input camera has none (an uncalibrated camera), a correction otherwise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Intrinsics {
    /// s, k1, k2.
    pub(super) theta: [f64; 3],
}

impl Default for Intrinsics {
    fn default() -> Self {
        Self {
            theta: [1.0, 0.0, 0.0],
        }
    }
}

impl Intrinsics {
    /// The pixel of camera-frame point `xc`.
    pub(super) fn pixel(&self, k: &Matrix3<f64>, xc: &Vector3<f64>) -> [f64; 2] {
        let [s, k1, k2] = self.theta;
        let (xn, yn) = (xc.x / xc.z, xc.y / xc.z);
        let r2 = xn * xn + yn * yn;
        let d = 1.0 + k1 * r2 + k2 * r2 * r2;
        [
            k[(0, 2)] + s * k[(0, 0)] * xn * d,
            k[(1, 2)] + s * k[(1, 1)] * yn * d,
        ]
    }

    /// The pixel's derivatives: by the camera-frame point (2 × 3) and by (s, k1, k2) (2 × 3).
    pub(super) fn jacobians(&self, k: &Matrix3<f64>, xc: &Vector3<f64>) -> (M23, M23) {
        let [s, k1, k2] = self.theta;
        let (fx, fy) = (k[(0, 0)], k[(1, 1)]);
        let z = xc.z;
        let (xn, yn) = (xc.x / z, xc.y / z);
        let r2 = xn * xn + yn * yn;
        let d = 1.0 + k1 * r2 + k2 * r2 * r2;
        // d(d)/d(xn) = 2 g xn, d(d)/d(yn) = 2 g yn.
        let g = k1 + 2.0 * k2 * r2;
        let (au, av) = (s * fx, s * fy);
        let jd = nalgebra::Matrix2::new(
            au * (d + 2.0 * g * xn * xn),
            au * 2.0 * g * xn * yn,
            av * 2.0 * g * xn * yn,
            av * (d + 2.0 * g * yn * yn),
        );
        let jn = M23::new(1.0 / z, 0.0, -xn / z, 0.0, 1.0 / z, -yn / z);
        let jt = M23::new(
            fx * xn * d,
            au * xn * r2,
            au * xn * r2 * r2,
            fy * yn * d,
            av * yn * r2,
            av * yn * r2 * r2,
        );
        (jd * jn, jt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The analytic derivatives against central differences.
    #[test]
    fn intrinsic_jacobians_match_finite_differences() {
        let k = Matrix3::new(700.0, 0.0, 380.0, 0.0, 690.0, 290.0, 0.0, 0.0, 1.0);
        let intr = Intrinsics {
            theta: [1.07, -0.11, 0.03],
        };
        let xc = Vector3::new(0.21, -0.14, 0.8);
        let (jx, jt) = intr.jacobians(&k, &xc);
        let h = 1e-6;
        for a in 0..3 {
            let (mut p, mut m) = (xc, xc);
            p[a] += h;
            m[a] -= h;
            let (up, um) = (intr.pixel(&k, &p), intr.pixel(&k, &m));
            for r in 0..2 {
                let num = (up[r] - um[r]) / (2.0 * h);
                assert!((num - jx[(r, a)]).abs() < 1e-5 * num.abs().max(1.0), "x {r},{a}");
            }
            let (mut tp, mut tm) = (intr, intr);
            tp.theta[a] += h;
            tm.theta[a] -= h;
            let (up, um) = (tp.pixel(&k, &xc), tm.pixel(&k, &xc));
            for r in 0..2 {
                let num = (up[r] - um[r]) / (2.0 * h);
                assert!((num - jt[(r, a)]).abs() < 1e-5 * num.abs().max(1.0), "θ {r},{a}");
            }
        }
    }
}
