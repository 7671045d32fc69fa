//! The adjustment's camera model: a vehicle's six parameters to its camera, and the projection of a
//! point into it (undistorted pixels: the observations are undistorted once, before the adjustment).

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
