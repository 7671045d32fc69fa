//! The photomosaic pipeline of the paper's §5: features → matching → registration → non-consecutive
//! pairs → global alignment → blending → georeferenced output.
//!
//! Key decision: every stage is a plain function over plain data, and the stages meet in one contract,
//! [`ImagePlacement`]: a homography from an image's *undistorted* pixel coordinates to metres in {W}.
//! Registration and alignment produce placements; blending and output consume them; a user with
//! placements from elsewhere can run the second half alone.

use std::path::PathBuf;

/// Where one image lies on the bottom.
#[derive(Debug, Clone, PartialEq)]
pub struct ImagePlacement {
    /// The image file.
    pub file: PathBuf,
    /// Dive-clock time of the image, s.
    pub time: f64,
    /// Maps homogeneous undistorted pixel coordinates `[u, v, 1]` (pinhole with the camera's fx, fy, cx, cy;
    /// apply the camera's distortion to reach the stored pixel) to `[north, east, 1]` in {W}, metres.
    pub image_to_world: nalgebra::Matrix3<f64>,
}
