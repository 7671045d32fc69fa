//! The camera model shared by the simulator (which renders through it) and the mosaic (which undoes it):
//! OpenCV's pinhole with radial (k1, k2, k3) and tangential (p1, p2) distortion, and the one place that
//! distorts and undistorts points ([`Lens`]).
//!
//! Key decision: every crate that maps between stored (distorted) pixels and the pinhole calls [`Lens`]
//! (or [`CameraModel`]'s methods, which are its), so the simulator's rendering, the mosaic's undistortion
//! and the counts in the frames cannot disagree about the lens. The coefficients mean what they mean in
//! OpenCV's `calibrateCamera` (`distCoeffs = [k1, k2, p1, p2, k3]`), so a calibration made there is
//! copied, not converted.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// A pinhole camera with OpenCV's distortion (Brown–Conrady: radial k1, k2, k3; tangential p1, p2),
/// looking along its optical axis.
///
/// Pixel coordinates have their origin at the centre of the top-left pixel, u to the right, v down.
/// The camera is mounted on the vehicle looking down: its optical axis is {V}'s +z, image u along {V}'s +y
/// (starboard), image v along {V}'s −x (aft), so "up" in the picture is the vehicle's bow.
///
/// `p1`, `p2` and `k3` are optional in its files (0 when absent, and left out when 0), so the files
/// written before they existed still load and a distortion-free camera's file does not change.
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
    /// Tangential distortion coefficient p1 (OpenCV's).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub p1: f64,
    /// Tangential distortion coefficient p2 (OpenCV's).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub p2: f64,
    /// Radial distortion coefficient of r⁶.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub k3: f64,
    /// Camera centre in {V}, metres.
    pub offset_m: [f64; 3],
}

/// A distortion-free pinhole of the Ictineu's downward camera's size and focal length, mounted at {V}'s
/// origin: what a struct literal that names only some fields starts from
/// (`CameraModel { fx: 800.0, ..Default::default() }`).
impl Default for CameraModel {
    fn default() -> Self {
        Self {
            k1: 0.0,
            k2: 0.0,
            offset_m: [0.0; 3],
            ..Self::ictineu_downward()
        }
    }
}

/// The lens of a [`CameraModel`]: its intrinsics and distortion, the one implementation of OpenCV's
/// distortion model and of its inverse.
///
/// Normalised coordinates (x, y) = (X/Z, Y/Z) of a camera-frame point; with r² = x² + y²,
/// the distorted point is x·(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²) (and y alike, the
/// tangential terms swapped), and the pixel is (cx + fx·x_d, cy + fy·y_d) — OpenCV's `projectPoints`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lens {
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels.
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
    /// Radial r².
    pub k1: f64,
    /// Radial r⁴.
    pub k2: f64,
    /// Tangential p1.
    pub p1: f64,
    /// Tangential p2.
    pub p2: f64,
    /// Radial r⁶.
    pub k3: f64,
}

/// Iterations of [`Lens::unproject_normalised`]'s fixed point, at most.
const FIXED_POINT_ITERATIONS: usize = 50;
/// … which stops when an iteration moves the point by less than this (normalised units, |dx| + |dy|).
const FIXED_POINT_TOLERANCE: f64 = 1e-13;

impl Lens {
    /// The radial factor and the tangential offsets at normalised (x, y).
    #[inline]
    fn terms(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let r2 = x * x + y * y;
        let d = 1.0 + self.k1 * r2 + self.k2 * r2 * r2 + self.k3 * r2 * r2 * r2;
        let tx = 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x);
        let ty = self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y;
        (d, tx, ty)
    }

    /// Whether the lens distorts at all (every coefficient 0: distorted and undistorted pixels agree).
    pub fn is_pinhole(&self) -> bool {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
            .iter()
            .all(|&k| k == 0.0)
    }

    /// Distorted pixel from a normalised image point (x/z, y/z) of the camera frame.
    #[inline]
    pub fn project_normalised(&self, xn: f64, yn: f64) -> (f64, f64) {
        let (d, tx, ty) = self.terms(xn, yn);
        (
            self.cx + self.fx * xn * d + self.fx * tx,
            self.cy + self.fy * yn * d + self.fy * ty,
        )
    }

    /// Normalised image point of a distorted pixel: the inverse of [`Self::project_normalised`].
    ///
    /// Fixed-point iteration x ← (x_d − t(x)) / d(x), which contracts wherever the distortion changes
    /// slower than the radius (every real lens inside its image); it stops when a step moves the point
    /// by less than 1e-13 (≈ 1e-10 px at a focal length of 1000 px). Where it has not converged after
    /// 50 iterations (a strong fisheye-like distortion far out in the corners) Newton's method on the
    /// forward model finishes it. Round trip `project(unproject(u, v))` to under 1e-9 px across the
    /// image for the unit tests' OpenCV calibrations.
    pub fn unproject_normalised(&self, u: f64, v: f64) -> (f64, f64) {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        let (mut x, mut y) = (xd, yd);
        for _ in 0..FIXED_POINT_ITERATIONS {
            let (d, tx, ty) = self.terms(x, y);
            let (nx, ny) = ((xd - tx) / d, (yd - ty) / d);
            let done = (nx - x).abs() + (ny - y).abs() < FIXED_POINT_TOLERANCE;
            x = nx;
            y = ny;
            if done {
                return (x, y);
            }
        }
        // Diverged or still creeping: Newton from whichever of the last iterate and the distorted point
        // itself the forward model puts closer.
        let miss = |x: f64, y: f64| {
            let (d, tx, ty) = self.terms(x, y);
            (x * d + tx - xd).abs() + (y * d + ty - yd).abs()
        };
        let start = if miss(x, y) < miss(xd, yd) {
            (x, y)
        } else {
            (xd, yd)
        };
        self.newton(xd, yd, start.0, start.1)
    }

    /// Newton's method for the normalised point whose distortion is (xd, yd), from (x, y).
    fn newton(&self, xd: f64, yd: f64, mut x: f64, mut y: f64) -> (f64, f64) {
        let distorted = |x: f64, y: f64| {
            let (d, tx, ty) = self.terms(x, y);
            (x * d + tx, y * d + ty)
        };
        for _ in 0..20 {
            let (fx, fy) = distorted(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() + ey.abs() < FIXED_POINT_TOLERANCE {
                break;
            }
            let h = 1e-7;
            let (ax, ay) = distorted(x + h, y);
            let (bx, by) = distorted(x, y + h);
            let (j11, j21, j12, j22) = ((ax - fx) / h, (ay - fy) / h, (bx - fx) / h, (by - fy) / h);
            let det = j11 * j22 - j12 * j21;
            if !det.is_finite() || det.abs() < 1e-12 {
                break;
            }
            x -= (j22 * ex - j12 * ey) / det;
            y -= (-j21 * ex + j11 * ey) / det;
        }
        (x, y)
    }

    /// Undistorted pixel → stored (distorted) pixel.
    #[inline]
    pub fn distort_pixel(&self, uu: f64, vv: f64) -> (f64, f64) {
        self.project_normalised((uu - self.cx) / self.fx, (vv - self.cy) / self.fy)
    }

    /// Stored (distorted) pixel → undistorted pixel (the pinhole's pixel of the same ray).
    pub fn undistort_pixel(&self, u: f64, v: f64) -> (f64, f64) {
        let (x, y) = self.unproject_normalised(u, v);
        (self.cx + self.fx * x, self.cy + self.fy * y)
    }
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
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
            offset_m: [0.0, 0.0, 0.25],
        }
    }

    /// A distortion-free camera of `width` × `height` pixels, principal point at the image centre, square
    /// pixels, whose horizontal field of view is `hfov_deg`; mounted at {V}'s origin.
    pub fn from_fov(width: u32, height: u32, hfov_deg: f64) -> Self {
        let f = 0.5 * width as f64 / (0.5 * hfov_deg.to_radians()).tan();
        Self {
            width,
            height,
            fx: f,
            fy: f,
            cx: 0.5 * (width as f64 - 1.0),
            cy: 0.5 * (height as f64 - 1.0),
            ..Self::default()
        }
    }

    /// Its lens (intrinsics and distortion).
    #[inline]
    pub fn lens(&self) -> Lens {
        Lens {
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            k1: self.k1,
            k2: self.k2,
            p1: self.p1,
            p2: self.p2,
            k3: self.k3,
        }
    }

    /// The distortion coefficients in OpenCV's order `[k1, k2, p1, p2, k3]`.
    pub fn distortion(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// Distorted pixel from a normalised image point (x/z, y/z) of the camera frame ([`Lens`]).
    pub fn project_normalised(&self, xn: f64, yn: f64) -> (f64, f64) {
        self.lens().project_normalised(xn, yn)
    }

    /// Normalised image point of a distorted pixel ([`Lens::unproject_normalised`]).
    pub fn unproject_normalised(&self, u: f64, v: f64) -> (f64, f64) {
        self.lens().unproject_normalised(u, v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corners_and_centre(cam: &CameraModel) -> Vec<(f64, f64)> {
        let (w, h) = (cam.width as f64 - 1.0, cam.height as f64 - 1.0);
        vec![
            (0.0, 0.0),
            (w, h),
            (w, 0.0),
            (0.0, h),
            (cam.cx, cam.cy),
            (100.0, 500.0),
        ]
    }

    /// The Ictineu's lens and OpenCV calibrations of two others, tangential and k3 terms included (a
    /// wide lens and an ordinary machine-vision lens): the round trip holds to a nanopixel.
    #[test]
    fn unproject_inverts_project_across_the_frame() {
        let wide = CameraModel {
            width: 1920,
            height: 1080,
            fx: 1100.0,
            fy: 1104.0,
            cx: 955.0,
            cy: 545.0,
            k1: -0.28,
            k2: 0.09,
            p1: 0.0012,
            p2: -0.0008,
            k3: -0.012,
            ..Default::default()
        };
        let ordinary = CameraModel {
            width: 1360,
            height: 1024,
            fx: 1736.5,
            fy: 1738.0,
            cx: 687.0,
            cy: 507.0,
            k1: 0.09,
            k2: 0.16,
            p1: -0.0007,
            p2: 0.0011,
            k3: 0.2,
            ..Default::default()
        };
        for cam in [CameraModel::ictineu_downward(), wide, ordinary] {
            for (u, v) in corners_and_centre(&cam) {
                let (x, y) = cam.unproject_normalised(u, v);
                let (u2, v2) = cam.project_normalised(x, y);
                assert!(
                    (u - u2).abs() < 1e-9 && (v - v2).abs() < 1e-9,
                    "{u},{v} -> {u2},{v2}"
                );
            }
        }
    }

    /// The Newton finish alone, from the distorted point itself, inverts a strong distortion.
    #[test]
    fn newton_inverts_the_distortion_from_a_poor_start() {
        let lens = CameraModel {
            k1: -0.3,
            k2: 0.1,
            p1: 0.002,
            p2: -0.001,
            k3: 0.05,
            ..Default::default()
        }
        .lens();
        let (x, y) = (0.55, -0.4);
        let (d, tx, ty) = lens.terms(x, y);
        let (xd, yd) = (x * d + tx, y * d + ty);
        let (x2, y2) = lens.newton(xd, yd, xd, yd);
        assert!((x2 - x).abs() < 1e-12 && (y2 - y).abs() < 1e-12, "{x2},{y2}");
    }

    /// The forward model against OpenCV's `projectPoints` formula written out by hand.
    #[test]
    fn distortion_is_opencvs() {
        let cam = CameraModel {
            k1: 0.1,
            k2: -0.05,
            p1: 0.01,
            p2: -0.02,
            k3: 0.003,
            ..Default::default()
        };
        let (x, y) = (0.3, -0.2);
        let r2: f64 = 0.13;
        let radial = 1.0 + 0.1 * r2 - 0.05 * r2 * r2 + 0.003 * r2.powi(3);
        let xd = x * radial + 2.0 * 0.01 * x * y - 0.02 * (r2 + 2.0 * x * x);
        let yd = y * radial + 0.01 * (r2 + 2.0 * y * y) + 2.0 * -0.02 * x * y;
        let (u, v) = cam.project_normalised(x, y);
        assert!((u - (cam.cx + cam.fx * xd)).abs() < 1e-9);
        assert!((v - (cam.cy + cam.fy * yd)).abs() < 1e-9);
        let (uu, vv) = cam.lens().undistort_pixel(u, v);
        assert!((uu - (cam.cx + cam.fx * x)).abs() < 1e-9 && (vv - (cam.cy + cam.fy * y)).abs() < 1e-9);
    }

    #[test]
    fn old_files_without_tangential_terms_still_load() {
        let old = r#"{"width":768,"height":576,"fx":665.0,"fy":665.0,"cx":383.5,"cy":287.5,"k1":-0.12,"k2":0.02,"offset_m":[0.0,0.0,0.25]}"#;
        let cam: CameraModel = serde_json::from_str(old).expect("loads");
        assert_eq!(cam, CameraModel::ictineu_downward());
        assert_eq!(serde_json::to_string(&cam).expect("writes"), old);
    }

    #[test]
    fn field_of_view_gives_the_focal_length() {
        let cam = CameraModel::from_fov(1000, 800, 90.0);
        assert!((cam.fx - 500.0).abs() < 1e-9 && cam.fx == cam.fy);
        assert!(cam.lens().is_pinhole());
    }
}
