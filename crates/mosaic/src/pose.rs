//! A camera in {W} and the homography that carries its normalised image coordinates onto a bottom plane.
//!
//! The geometry floor (`benches/geometry_floor.rs`) places a dive's images from the simulator's true
//! poses with these; a pose-based placement elsewhere should use them too, so the camera's axes ({V} +y =
//! image u, {V} −x = image v, {V} +z = optical axis, as [`types::CameraModel`] documents them) are written
//! once.

use nalgebra::{Matrix3, Vector3};

/// A camera's centre in {W} (north, east, down, m) and its rotation camera → {W}.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// North, east, down of the optical centre, m.
    pub centre: [f64; 3],
    /// Camera frame → {W}.
    pub r_wc: Matrix3<f64>,
}

/// Camera frame → {V}: camera x (image u) is {V} +y, camera y (image v) is {V} −x, z is {V} +z.
pub fn camera_to_vehicle() -> Matrix3<f64> {
    Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
}

/// {V} → {W} for ZYX Euler angles (Fossen): R = Rz(yaw) · Ry(pitch) · Rx(roll), nalgebra's
/// roll–pitch–yaw order.
pub fn vehicle_rotation(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    nalgebra::Rotation3::from_euler_angles(roll, pitch, yaw).into_inner()
}

impl CameraPose {
    /// The camera of a vehicle at (north, east, down) with the given attitude (radians), mounted as
    /// `camera` says ([`types::CameraModel::offset_m`] in {V}).
    pub fn from_vehicle(
        camera: &types::CameraModel,
        north: f64,
        east: f64,
        down: f64,
        roll: f64,
        pitch: f64,
        yaw: f64,
    ) -> Self {
        let r_wv = vehicle_rotation(roll, pitch, yaw);
        let c = Vector3::new(north, east, down) + r_wv * Vector3::from(camera.offset_m);
        Self {
            centre: [c[0], c[1], c[2]],
            r_wc: r_wv * camera_to_vehicle(),
        }
    }
}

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
    #[test]
    fn the_vehicle_rotation_is_fossens_zyx() {
        use nalgebra::{Rotation3, Vector3};
        let (roll, pitch, yaw) = (0.05, -0.08, 2.0);
        let z = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        let y = Rotation3::from_axis_angle(&Vector3::y_axis(), pitch);
        let x = Rotation3::from_axis_angle(&Vector3::x_axis(), roll);
        let r = vehicle_rotation(roll, pitch, yaw);
        assert!((r - (z * y * x).into_inner()).abs().max() < 1e-12);
        // Level, the bow points along the heading, clockwise from north.
        let bow = vehicle_rotation(0.0, 0.0, yaw) * Vector3::x();
        assert!((bow - Vector3::new(yaw.cos(), yaw.sin(), 0.0)).norm() < 1e-12);
    }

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
