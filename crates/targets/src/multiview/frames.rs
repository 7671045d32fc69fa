//! Shells detected in the raw frames, as rays.

use crate::detect::{Detection, Raster, TargetConfig, TargetError, detect};
use crate::dive_files;
use crate::error::DiveFileError;
use crate::geometry::{FramePose, V3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;
use types::CameraModel;

/// A shell detected in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameDetection {
    /// Distorted pixel of the centre, [column, row].
    pub pixel: [f64; 2],
    /// Unit direction of the ray in {W}.
    pub ray: V3,
    /// Angular length of the shell, rad (its length in m over its range).
    pub angular_length: f64,
    /// Axis of the shell in the undistorted image, rad from +column towards +row.
    pub axis_rad: f64,
    /// Length over width.
    pub aspect: f64,
    /// [`Detection::strength`].
    pub strength: f64,
}

/// One frame's detections with its pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Where it was taken.
    pub pose: FramePose,
    /// What it shows.
    pub detections: Vec<FrameDetection>,
}

/// Ranges from the camera (m) of the detection bands: a shell's length in pixels is `L·f/range`.
pub const RANGE_BANDS: [[f64; 2]; 2] = [[0.28, 0.75], [0.09, 0.3]];

/// Weakest detection ([`Detection::strength`]) a frame keeps. The raw frames' texture (streaks of the
/// rock, grain of the silt) passes the detector's separate contrast, signal-to-clutter and outline tests
/// barely, each on its own margin; a shell passes most of them well, so the product of the margins
/// ([`Detection::strength`]) separates them: the floor sits well below a shell's typical strength and
/// above the texture's.
pub const FRAME_MIN_STRENGTH: f64 = 0.06;

/// Largest signal-to-clutter floor ([`TargetConfig::min_snr`]) of the frames' detection: in the frames
/// the strength floor ([`FRAME_MIN_STRENGTH`]) and a second view weed out the texture, while a shell in a
/// colony, its annulus busy with its neighbours, often measures 3–3.5.
pub const FRAME_MIN_SNR: f64 = 3.0;

/// Runs the detector on a raw grey frame in each band of ranges from the camera (m) and turns the
/// detections into rays; the same shell found in two bands is kept once (the stronger). Detections
/// weaker than [`FRAME_MIN_STRENGTH`] are dropped.
pub fn detect_in_frame(
    gray: &[f32],
    camera: &CameraModel,
    pose: &FramePose,
    cfg: &TargetConfig,
    bands: &[[f64; 2]],
) -> Result<Vec<FrameDetection>, TargetError> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    if gray.len() != w * h {
        return Err(TargetError::Raster(format!(
            "{} samples for the camera's {w} × {h}",
            gray.len()
        )));
    }
    let f = 0.5 * (camera.fx + camera.fy);
    let mut all: Vec<(Detection, f64)> = Vec::new();
    for &band in bands {
        // A nominal ground sampling distance at the band's geometric mean range, and the length range
        // widened so that it holds every shell of the band in pixels.
        let mid = (band[0] * band[1]).sqrt();
        let mpp = mid / f;
        let bcfg = TargetConfig {
            min_diameter_m: cfg.min_diameter_m * mid / band[1],
            max_diameter_m: cfg.max_diameter_m * mid / band[0],
            fit_near_scale: true,
            min_snr: cfg.min_snr.min(FRAME_MIN_SNR),
            clutter_from_bright_side: true,
            ..cfg.clone()
        };
        let r = Raster {
            data: gray,
            width: w,
            height: h,
            valid: None,
            metres_per_pixel: mpp,
        };
        for d in detect(&r, &bcfg)? {
            if d.strength() >= FRAME_MIN_STRENGTH {
                all.push((d, mpp));
            }
        }
    }
    // One per shell: strongest first, a detection whose centre lies inside a kept one's ellipse (or the
    // other way round) is the same shell seen in the other band.
    all.sort_by(|a, b| b.0.strength().total_cmp(&a.0.strength()));
    let mut kept: Vec<(Detection, f64)> = Vec::new();
    for (d, mpp) in all {
        let inside = |a: &Detection, ampp: f64, x: f64, y: f64| {
            let (sn, cs) = a.axis_rad.sin_cos();
            let (dx, dy) = (x - a.col, y - a.row);
            let u = (dx * cs + dy * sn) / (0.5 * a.diameter_m / ampp);
            let v = (-dx * sn + dy * cs) / (0.5 * a.width_m / ampp);
            u * u + v * v <= 1.0
        };
        if kept
            .iter()
            .any(|(k, kmpp)| inside(k, *kmpp, d.col, d.row) || inside(&d, mpp, k.col, k.row))
        {
            continue;
        }
        kept.push((d, mpp));
    }
    Ok(kept
        .iter()
        .map(|(d, mpp)| {
            let (xn, yn) = camera.unproject_normalised(d.col, d.row);
            // The length's two ends, undistorted, give the angular length and the axis.
            let half = 0.5 * d.diameter_m / mpp;
            let (sn, cs) = d.axis_rad.sin_cos();
            let (x0, y0) = camera.unproject_normalised(d.col - half * cs, d.row - half * sn);
            let (x1, y1) = camera.unproject_normalised(d.col + half * cs, d.row + half * sn);
            let r2 = xn * xn + yn * yn;
            FrameDetection {
                pixel: [d.col, d.row],
                ray: pose.ray(xn, yn),
                // A flat shell's normalised length is its length over its depth, and the depth is the
                // range times the cosine of the ray's angle to the optical axis.
                angular_length: (x1 - x0).hypot(y1 - y0) / (1.0 + r2).sqrt(),
                axis_rad: (y1 - y0).atan2(x1 - x0),
                aspect: (d.diameter_m / d.width_m.max(1e-9)).max(1.0),
                strength: d.strength(),
            }
        })
        .collect())
}

/// The frames of a dive folder: `camera.toml`, the log's down-camera image events, `nav.csv`
/// (smoothed navigation: `time,x,y,z,yaw`, yaw in degrees), each image detected.
pub fn dive_frames(
    dive: &Path,
    cfg: &TargetConfig,
    bands: &[[f64; 2]],
    every: usize,
) -> Result<(CameraModel, Vec<Frame>), DiveFileError> {
    dive_frames_where(dive, cfg, bands, every, &|_| true)
}

/// [`dive_frames`] of the images whose time `keep` accepts.
pub fn dive_frames_where(
    dive: &Path,
    cfg: &TargetConfig,
    bands: &[[f64; 2]],
    every: usize,
    keep: &(dyn Fn(f64) -> bool + Sync),
) -> Result<(CameraModel, Vec<Frame>), DiveFileError> {
    let camera = dive_files::read_camera(dive)?;
    let nav = dive_files::read_nav(dive)?;
    let events: Vec<_> = dive_files::read_down_images(dive)?
        .into_iter()
        .filter(|e| keep(e.time))
        .step_by(every.max(1))
        .collect();
    let frames: Vec<Result<Option<Frame>, DiveFileError>> = events
        .par_iter()
        .map(|e| {
            let Some(pose) = nav.at(e.time) else {
                return Ok(None);
            };
            let path = dive_io::DiveFolder::new(dive).file(&e.file);
            let gray = dive_files::read_frame_gray(&path, &camera)?;
            let detections = detect_in_frame(&gray, &camera, &pose, cfg, bands)
                .map_err(|x| DiveFileError::file(&path, x))?;
            Ok(Some(Frame { pose, detections }))
        })
        .collect();
    let mut out = Vec::new();
    for f in frames {
        if let Some(f) = f? {
            out.push(f);
        }
    }
    Ok((camera, out))
}
