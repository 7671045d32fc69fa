//! What the inputs must satisfy and what they give directly: the input checks, the camera matrix and
//! the navigation's similarity per image.

use super::PoseInput;
use crate::MosaicError;
use nalgebra::Matrix3;

pub(super) fn validate(images: &[PoseInput], camera: &types::CameraModel) -> Result<(), MosaicError> {
    if images.is_empty() {
        return Err(MosaicError::BadInput("no images".into()));
    }
    if !(camera.fx > 0.0 && camera.fy > 0.0 && camera.width >= 16 && camera.height >= 16) {
        return Err(MosaicError::BadInput(format!(
            "camera model unusable: {camera:?}"
        )));
    }
    for p in images {
        let fields = [
            ("time", p.time),
            ("north", p.north),
            ("east", p.east),
            ("yaw_rad", p.yaw_rad),
            ("altitude_m", p.altitude_m),
            ("sigma_north", p.sigma_north),
            ("sigma_east", p.sigma_east),
            ("sigma_yaw", p.sigma_yaw),
        ];
        if let Some((name, v)) = fields.iter().find(|(_, v)| !v.is_finite()) {
            return Err(MosaicError::BadInput(format!(
                "{}: {name} is {v}",
                p.file.display()
            )));
        }
        if p.altitude_m <= 0.0 {
            return Err(MosaicError::BadInput(format!(
                "{}: altitude_m is {} (must be > 0)",
                p.file.display(),
                p.altitude_m
            )));
        }
    }
    Ok(())
}

/// Normalised camera coordinates → undistorted pixels.
pub fn camera_matrix(camera: &types::CameraModel) -> Matrix3<f64> {
    Matrix3::new(
        camera.fx, 0.0, camera.cx, 0.0, camera.fy, camera.cy, 0.0, 0.0, 1.0,
    )
}

/// The navigation's similarity for one image: normalised camera coordinates (x_n, y_n) → {W} (north, east).
///
/// The ray through (x_n, y_n) meets the bottom at altitude·(x_n, y_n) in the camera frame; camera x is {V}'s
/// +y (starboard), camera y is {V}'s −x (aft); then the camera offset in {V}, the yaw, and the position.
pub fn nav_similarity(pose: &PoseInput, camera: &types::CameraModel) -> Matrix3<f64> {
    let (s, c) = pose.yaw_rad.sin_cos();
    let a = pose.altitude_m;
    let (ox, oy) = (camera.offset_m[0], camera.offset_m[1]);
    let tn = pose.north + c * ox - s * oy;
    let te = pose.east + s * ox + c * oy;
    Matrix3::new(-a * s, -a * c, tn, a * c, -a * s, te, 0.0, 0.0, 1.0)
}
