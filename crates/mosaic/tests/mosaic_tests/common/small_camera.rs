//! The small test camera of the blend and georeference tests: 160 × 120 px, 150 px focal length.

use types::CameraModel;

/// The test camera with radial distortion `k1`.
pub fn small_camera(k1: f64) -> CameraModel {
    CameraModel {
        width: 160,
        height: 120,
        fx: 150.0,
        fy: 150.0,
        cx: 79.5,
        cy: 59.5,
        k1,
        ..Default::default()
    }
}
