//! The homography that carries a camera's normalised image coordinates onto a bottom plane.
//!
//! The camera in {W} itself — its pose from the vehicle's, the axes ({V} +y = image u, {V} −x = image v,
//! {V} +z = optical axis, as [`types::CameraModel`] documents them) — is [`types::geometry`]'s, shared
//! with the simulator and re-exported here; a pose-based placement uses these, so the axes are written
//! once.

use nalgebra::{Matrix3, Vector3};
pub use types::geometry::{CameraPose, camera_to_vehicle, vehicle_rotation};

/// Normalised camera coordinates (x_n, y_n, 1) → {W} (north, east, 1) through the plane whose depth is
/// `depth` under the camera centre and rises by `slope` = (∂depth/∂north, ∂depth/∂east).
///
/// The ray C + λ R x meets the plane z = depth + g·(p − C) at λ = h / q with h = depth − C_z and
/// q = (−g_n, −g_e, 1) · R x, so (N, E, 1) ∝ (C_n q + h (R x)_n, C_e q + h (R x)_e, q): linear in x.
pub fn plane_homography(pose: &CameraPose, depth: f64, slope: [f64; 2]) -> Matrix3<f64> {
    let r = &pose.r_wc;
    let g = Vector3::new(-slope[0], -slope[1], 1.0).transpose() * r;
    let h = depth - pose.centre[2];
    let (cn, ce) = (pose.centre[0], pose.centre[1]);
    Matrix3::new(
        cn * g[0] + h * r[(0, 0)],
        cn * g[1] + h * r[(0, 1)],
        cn * g[2] + h * r[(0, 2)],
        ce * g[0] + h * r[(1, 0)],
        ce * g[1] + h * r[(1, 1)],
        ce * g[2] + h * r[(1, 2)],
        g[0],
        g[1],
        g[2],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_level_camera_over_a_flat_bottom_is_the_navigation_similarity() {
        let camera = types::CameraModel {
            offset_m: [0.1, -0.05, 0.25],
            ..types::CameraModel::ictineu_downward()
        };
        let pose = crate::PoseInput {
            file: "x".into(),
            time: 0.0,
            north: 2.0,
            east: -1.0,
            yaw_rad: 0.7,
            altitude_m: 0.5,
            sigma_north: 0.1,
            sigma_east: 0.1,
            sigma_yaw: 0.01,
            depth_m: f64::NAN,
            sigma_depth: f64::NAN,
            sigma_altitude: f64::NAN,
            roll_pitch_rad: [0.0; 2],
            dead_reckoning: [f64::NAN; 2],
        };
        let c = CameraPose::from_vehicle(&camera, 2.0, -1.0, 24.0, 0.0, 0.0, 0.7);
        let h = plane_homography(&c, 24.25 + 0.5, [0.0, 0.0]);
        let s = crate::register::nav_similarity(&pose, &camera);
        let d = h / h[(2, 2)] - s;
        assert!(d.abs().max() < 1e-12, "{h} vs {s}");
    }

    #[test]
    fn points_of_a_sloped_plane_map_back_onto_it() {
        let camera = types::CameraModel::ictineu_downward();
        let c = CameraPose::from_vehicle(&camera, 1.0, 3.0, 20.0, 0.05, -0.08, 2.0);
        let (depth, slope) = (20.8, [0.15, -0.1]);
        let h = plane_homography(&c, depth, slope);
        for p in [[1.1, 3.05], [0.8, 2.7], [1.3, 3.2]] {
            let z = depth + slope[0] * (p[0] - c.centre[0]) + slope[1] * (p[1] - c.centre[1]);
            let x = c.r_wc.transpose() * (Vector3::new(p[0], p[1], z) - Vector3::from(c.centre));
            let q = h * Vector3::new(x[0] / x[2], x[1] / x[2], 1.0);
            assert!((q[0] / q[2] - p[0]).abs() < 1e-12 && (q[1] / q[2] - p[1]).abs() < 1e-12);
        }
    }
}
