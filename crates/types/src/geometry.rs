//! Camera geometry in {W}: the vehicle's attitude as a rotation, the camera's mounting on the vehicle,
//! and the projection of a {W} point into the image.
//!
//! Key decision: written once, here, because the simulator renders through these conventions and the
//! mosaic inverts them; two copies that disagree by one axis or one sign would place every image wrong
//! with no error to show it. The axes are [`CameraModel`]'s: optical axis {V} +z, image u along {V} +y,
//! image v along {V} −x. The lens (pinhole with k1, k2 radial distortion) is [`CameraModel`]'s own
//! ([`CameraModel::project_normalised`], [`CameraModel::unproject_normalised`]).

use crate::{CameraModel, TruthPose};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// Camera frame → {V}: camera x (image u) is {V} +y, camera y (image v) is {V} −x, camera z (the
/// optical axis) is {V} +z.
pub fn camera_to_vehicle() -> Matrix3<f64> {
    Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
}

/// {V} → {W} for ZYX Euler angles (Fossen), radians: R = Rz(yaw) · Ry(pitch) · Rx(roll), yaw clockwise
/// from north (the same matrix as `nalgebra::Rotation3::from_euler_angles(roll, pitch, yaw)`).
pub fn vehicle_rotation(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    Matrix3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

/// The vehicle's pose in {W}: the origin of {V} (north, east, down, m) and its ZYX Euler attitude (rad);
/// the camera's mounting comes from [`CameraModel::offset_m`] and its axes from [`CameraModel`]'s
/// documentation (optical axis {V} +z, image u along {V} +y, image v along {V} −x).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VehiclePose {
    /// North, m.
    pub x: f64,
    /// East, m.
    pub y: f64,
    /// Down, m.
    pub z: f64,
    /// Roll, rad.
    pub roll: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Yaw, rad, clockwise from north.
    pub yaw: f64,
}

impl VehiclePose {
    /// Level pose at (x, y, z) with heading `yaw`.
    pub fn level(x: f64, y: f64, z: f64, yaw: f64) -> Self {
        Self::from_eta([x, y, z, 0.0, 0.0, yaw])
    }

    /// The pose `eta` = `[x, y, z, roll, pitch, yaw]` (Fossen's notation, as a vehicle state holds it).
    pub fn from_eta([x, y, z, roll, pitch, yaw]: [f64; 6]) -> Self {
        Self {
            x,
            y,
            z,
            roll,
            pitch,
            yaw,
        }
    }

    /// The pose of a truth record.
    pub fn from_truth(t: &TruthPose) -> Self {
        Self::from_eta([t.x, t.y, t.z, t.roll, t.pitch, t.yaw])
    }

    /// Rotation {V} → {W}, ZYX Euler (Fossen): R = Rz(yaw) · Ry(pitch) · Rx(roll).
    pub fn rotation(&self) -> Matrix3<f64> {
        vehicle_rotation(self.roll, self.pitch, self.yaw)
    }

    /// The camera of this vehicle pose, mounted as `camera` says.
    pub fn camera(&self, camera: &CameraModel) -> CameraPose {
        CameraPose::from_vehicle(camera, self.x, self.y, self.z, self.roll, self.pitch, self.yaw)
    }

    /// The vehicle's origin in {W}.
    pub fn position(&self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, self.z)
    }
}

/// A camera's centre in {W} (north, east, down, m) and its rotation camera → {W}.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// North, east, down of the optical centre, m.
    pub centre: [f64; 3],
    /// Camera frame → {W}.
    pub r_wc: Matrix3<f64>,
}

impl CameraPose {
    /// The camera of a vehicle at (north, east, down) with the given attitude (radians), mounted as
    /// `camera` says ([`CameraModel::offset_m`] in {V}).
    pub fn from_vehicle(
        camera: &CameraModel,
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

    /// A {W} point in the camera frame (x along image u, y along image v, z along the optical axis), m.
    pub fn to_camera(&self, p_w: &Vector3<f64>) -> Vector3<f64> {
        self.r_wc.transpose() * (p_w - Vector3::from(self.centre))
    }

    /// Where a {W} point appears in `camera`'s image (distorted pixel), or `None` when it lies behind
    /// the camera or on its centre's plane.
    pub fn project(&self, camera: &CameraModel, p_w: &Vector3<f64>) -> Option<(f64, f64)> {
        let pc = self.to_camera(p_w);
        if pc.z <= 1e-9 {
            return None;
        }
        Some(camera.project_normalised(pc.x / pc.z, pc.y / pc.z))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_vehicle_rotation_is_fossens_zyx() {
        use nalgebra::Rotation3;
        let (roll, pitch, yaw) = (0.05, -0.08, 2.0);
        let z = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
        let y = Rotation3::from_axis_angle(&Vector3::y_axis(), pitch);
        let x = Rotation3::from_axis_angle(&Vector3::x_axis(), roll);
        let r = vehicle_rotation(roll, pitch, yaw);
        assert!((r - (z * y * x).into_inner()).abs().max() < 1e-12);
        assert_eq!(r, Rotation3::from_euler_angles(roll, pitch, yaw).into_inner());
        // Level, the bow points along the heading, clockwise from north.
        let bow = vehicle_rotation(0.0, 0.0, yaw) * Vector3::x();
        assert!((bow - Vector3::new(yaw.cos(), yaw.sin(), 0.0)).norm() < 1e-12);
    }

    #[test]
    fn a_level_camera_sees_the_point_below_it_at_the_principal_point_and_the_bow_up() {
        let camera = CameraModel::ictineu_downward();
        let pose = CameraPose::from_vehicle(&camera, 1.0, 2.0, 10.0, 0.0, 0.0, 0.0);
        let below = Vector3::new(1.0, 2.0, 12.0);
        let (u, v) = pose.project(&camera, &below).unwrap();
        assert!((u - camera.cx).abs() < 1e-9 && (v - camera.cy).abs() < 1e-9);
        let ahead = Vector3::new(1.5, 2.0, 12.0);
        assert!(pose.project(&camera, &ahead).unwrap().1 < camera.cy);
        assert!(pose.project(&camera, &Vector3::new(1.0, 2.0, 9.0)).is_none());
    }
}
