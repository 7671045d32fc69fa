//! The camera model shared by the simulator (which renders through it) and the mosaic (which undoes it).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A pinhole camera with two-coefficient radial distortion (Brown), looking along its optical axis.
///
/// Pixel coordinates have their origin at the centre of the top-left pixel, u to the right, v down.
/// The camera is mounted on the vehicle looking down: its optical axis is {V}'s +z, image u along {V}'s +y
/// (starboard), image v along {V}'s −x (aft), so "up" in the picture is the vehicle's bow.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CameraModel {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
    /// Radial distortion coefficient of r².
    pub k1: f64,
    /// Radial distortion coefficient of r⁴.
    pub k2: f64,
    /// Camera centre in {V}, metres.
    pub offset_m: [f64; 3],
}

impl CameraModel {
    /// The downward B/W camera of the paper's vehicle: 768×576, about 60° horizontal field of view in water.
    pub fn ictineu_downward() -> Self {
        Self {
            width: 768,
            height: 576,
            fx: 665.0,
            fy: 665.0,
            cx: 383.5,
            cy: 287.5,
            k1: -0.12,
            k2: 0.02,
            offset_m: [0.0, 0.0, 0.25],
        }
    }

    /// Distorted pixel from a normalised image point (x/z, y/z) of the camera frame.
    pub fn project_normalised(&self, xn: f64, yn: f64) -> (f64, f64) {
        let r2 = xn * xn + yn * yn;
        let d = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        (self.cx + self.fx * xn * d, self.cy + self.fy * yn * d)
    }

    /// Normalised image point of a distorted pixel (inverse of [`Self::project_normalised`], by fixed point
    /// iteration, exact to well under 1e-9 for the distortions of real lenses).
    pub fn unproject_normalised(&self, u: f64, v: f64) -> (f64, f64) {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let r2 = x * x + y * y;
            let d = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
            let (nx, ny) = (xd / d, yd / d);
            let done = (nx - x).abs() + (ny - y).abs() < 1e-13;
            x = nx;
            y = ny;
            if done {
                break;
            }
        }
        (x, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unproject_inverts_project_across_the_frame() {
        let cam = CameraModel::ictineu_downward();
        for &(u, v) in &[(0.0, 0.0), (767.0, 575.0), (383.5, 287.5), (100.0, 500.0)] {
            let (x, y) = cam.unproject_normalised(u, v);
            let (u2, v2) = cam.project_normalised(x, y);
            assert!(
                (u - u2).abs() < 1e-6 && (v - v2).abs() < 1e-6,
                "{u},{v} -> {u2},{v2}"
            );
        }
    }
}
