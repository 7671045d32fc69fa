//! Georeferenced frames as input: a folder of frames that each carry a GeoTIFF georeference, as AUV
//! processing chains write them. Each frame's geotransform gives its position, heading and pixel size,
//! taken as a navigation prior of a stated σ; nothing else is needed.
//!
//! Key decision: the frame's georeference is a prior, not truth — it was written from the vehicle's
//! navigation (centimetres between consecutive frames, drift over a dive) — so it enters the
//! registration exactly as a navigation table would, and the images' own evidence refines it. The
//! geotransform is read in its own CRS and carried to {W} through geodetic coordinates, so grid
//! convergence and the UTM scale factor are accounted for, not assumed away.

use super::{InputError, MosaicInputs};
use crate::PoseInput;
use std::path::{Path, PathBuf};
use types::{CameraModel, Geodetic};

/// How much the frames' georeference is trusted, and the camera assumed when none is given.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FramePrior {
    /// σ of each frame's position, m.
    pub sigma_m: f64,
    /// σ of each frame's heading, degrees.
    pub sigma_yaw_deg: f64,
    /// Horizontal field of view assumed for the camera, degrees: it fixes the focal length, and with the
    /// frames' pixel size the camera's height above the bottom; the bundle adjustment refines it.
    pub hfov_deg: f64,
}

impl Default for FramePrior {
    fn default() -> Self {
        Self {
            sigma_m: 0.1,
            sigma_yaw_deg: 1.0,
            hfov_deg: 42.0,
        }
    }
}

/// The files of `dir` a frame folder holds (`.tif`, `.tiff`, any case) in natural name order
/// (`2.tif` before `10.tif`).
pub fn frame_files(dir: &Path) -> Result<Vec<PathBuf>, InputError> {
    let read = |source| InputError::Read {
        file: dir.to_path_buf(),
        source,
    };
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(read)? {
        let path = entry.map_err(read)?.path();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if path.is_file() && matches!(ext.as_deref(), Some("tif" | "tiff")) {
            files.push(path);
        }
    }
    files.sort_by_key(|p| natural_key(p));
    Ok(files)
}

/// A name split into text and numbers, so that numbers compare by value.
pub(super) fn natural_key(path: &Path) -> Vec<(String, u128)> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut key = Vec::new();
    let mut text = String::new();
    let mut digits = String::new();
    for ch in name.chars() {
        if ch.is_ascii_digit() {
            digits.push(ch);
        } else {
            if !digits.is_empty() {
                key.push((std::mem::take(&mut text), digits.parse().unwrap_or(u128::MAX)));
                digits.clear();
            }
            text.push(ch);
        }
    }
    let last = if digits.is_empty() {
        0
    } else {
        digits.parse().unwrap_or(u128::MAX)
    };
    key.push((text, last));
    key
}

/// σ of a camera's height above the bottom read from its frame's pixel size, relative: the pixel size
/// was written from the vehicle's altimeter, good to a few per cent over rugose bottom.
const ALTITUDE_SIGMA_REL: f64 = 0.05;

/// σ of a camera's depth, m: a frame carries none, so the depths are free (about a common 0) and the
/// heights above the bottom, from the pixel sizes, place the cameras over the relief.
const UNKNOWN_DEPTH_SIGMA_M: f64 = 1.0;

/// One frame's georeference as a pose prior in {W}.
struct FramePose {
    north: f64,
    east: f64,
    yaw_rad: f64,
    /// Ground metres per pixel at the image centre.
    pixel_m: f64,
}

/// The map CRS a frame's georeference names, as a UTM zone and hemisphere.
fn utm_zone(file: &Path, crs: Option<geo::geotiff::Crs>) -> Result<(u8, bool), InputError> {
    let bad = |reason: String| InputError::Format {
        file: file.to_path_buf(),
        reason,
    };
    match crs {
        Some(geo::geotiff::Crs::Projected(epsg)) if (32601..=32660).contains(&epsg) => {
            Ok(((epsg - 32600) as u8, true))
        }
        Some(geo::geotiff::Crs::Projected(epsg)) if (32701..=32760).contains(&epsg) => {
            Ok(((epsg - 32700) as u8, false))
        }
        Some(c) => Err(bad(format!(
            "its georeference is in EPSG:{}; frames are read in a WGS 84 / UTM CRS (EPSG 326zz or 327zz)",
            c.epsg()
        ))),
        None => Err(bad(
            "its GeoTIFF tags name no EPSG code: the frame's CRS is unknown".into(),
        )),
    }
}

/// The geodetic position of a map point of a UTM zone.
fn geodetic(file: &Path, zone: (u8, bool), e: f64, n: f64) -> Result<Geodetic, InputError> {
    geo::from_utm(&geo::Utm {
        zone: zone.0,
        north: zone.1,
        easting_m: e,
        northing_m: n,
    })
    .map_err(|err| InputError::Format {
        file: file.to_path_buf(),
        reason: format!("its georeference ({e:.2} E, {n:.2} N) is not a UTM position: {err}"),
    })
}

/// The pose prior of `file` in the local frame (made at the first frame's centre when `frame` is
/// `None`), and the image's size.
fn frame_pose(file: &Path, frame: &mut Option<geo::LocalFrame>) -> Result<(FramePose, u32, u32), InputError> {
    let (img_width, img_height, georef) =
        geo::geotiff::read_header(file).map_err(|e| InputError::Format {
            file: file.to_path_buf(),
            reason: e.to_string(),
        })?;
    let bad = |reason: String| InputError::Format {
        file: file.to_path_buf(),
        reason,
    };
    let zone = utm_zone(file, georef.crs)?;
    let t = georef.transform;
    let c = t.0;
    // Image right (columns) and image down (rows) on the map, easting and northing per pixel. A frame
    // seen from above keeps the map's handedness: right × down points into the map (det < 0).
    let det = c[1] * c[5] - c[2] * c[4];
    if !(det.is_finite() && det < 0.0) {
        return Err(bad(format!(
            "its geotransform {c:?} is mirrored or degenerate: not a downward-looking frame on a map"
        )));
    }
    let (w, h) = (img_width as f64, img_height as f64);
    let (ce, cn) = t.apply(w / 2.0, h / 2.0);
    // One pixel up the image from the centre: the direction of image up, through geodetic coordinates.
    let (ue, un) = t.apply(w / 2.0, h / 2.0 - 1.0);
    let (re, rn) = t.apply(w / 2.0 + 1.0, h / 2.0);
    let centre = geodetic(file, zone, ce, cn)?;
    let f = frame.get_or_insert_with(|| geo::LocalFrame::new(centre));
    let p = f.to_ned(&centre);
    let up = f.to_ned(&geodetic(file, zone, ue, un)?);
    let right = f.to_ned(&geodetic(file, zone, re, rn)?);
    let (du, dr) = ([up[0] - p[0], up[1] - p[1]], [right[0] - p[0], right[1] - p[1]]);
    // Heading clockwise from north of image up, which the pose convention calls the vehicle's yaw.
    let yaw_rad = du[1].atan2(du[0]);
    let pixel_m = (du[0] * dr[1] - du[1] * dr[0]).abs().sqrt();
    let (width, height) = (
        u32::try_from(img_width).map_err(|_| bad("too wide".into()))?,
        u32::try_from(img_height).map_err(|_| bad("too tall".into()))?,
    );
    Ok((
        FramePose {
            north: p[0],
            east: p[1],
            yaw_rad,
            pixel_m,
        },
        width,
        height,
    ))
}

/// The poses of a folder of georeferenced frames ([`frame_files`] order, one second apart on the
/// dive clock): each frame's georeference as a prior of `prior`'s σ, a pinhole camera of `prior`'s
/// field of view (a guess: the bundle adjustment estimates the distortion, [`super::CameraPrior::PixelSize`]), and each camera's height above the bottom from its pixel size, taken as a
/// sounding. Every frame must have the first one's size and a UTM CRS.
pub fn frames_inputs(dir: &Path, prior: &FramePrior) -> Result<MosaicInputs, InputError> {
    if !(prior.hfov_deg > 1.0 && prior.hfov_deg < 170.0) {
        return Err(InputError::Format {
            file: dir.to_path_buf(),
            reason: format!(
                "hfov_deg = {}: a field of view is between 1° and 170°",
                prior.hfov_deg
            ),
        });
    }
    let files = frame_files(dir)?;
    if files.is_empty() {
        return Err(InputError::Format {
            file: dir.to_path_buf(),
            reason: "no .tif frames in the folder".into(),
        });
    }
    let mut frame = None;
    let mut size = None;
    let mut poses = Vec::with_capacity(files.len());
    let mut camera = None;
    for (k, file) in files.into_iter().enumerate() {
        let (pose, w, h) = frame_pose(&file, &mut frame)?;
        let (w0, h0) = *size.get_or_insert((w, h));
        if (w, h) != (w0, h0) {
            return Err(InputError::Format {
                file,
                reason: format!("{w}×{h} px, but the first frame is {w0}×{h0}: one camera takes every frame"),
            });
        }
        let cam = camera.get_or_insert_with(|| CameraModel::from_fov(w, h, prior.hfov_deg));
        poses.push(PoseInput {
            file,
            time: k as f64,
            north: pose.north,
            east: pose.east,
            yaw_rad: pose.yaw_rad,
            altitude_m: pose.pixel_m * cam.fx,
            sigma_altitude: ALTITUDE_SIGMA_REL * pose.pixel_m * cam.fx,
            sigma_north: prior.sigma_m,
            sigma_east: prior.sigma_m,
            sigma_yaw: prior.sigma_yaw_deg.to_radians(),
            depth_m: 0.0,
            sigma_depth: UNKNOWN_DEPTH_SIGMA_M,
            roll_pitch_rad: [0.0; 2],
            dead_reckoning: [f64::NAN; 2],
        });
    }
    let (Some(camera), Some(frame)) = (camera, frame) else {
        return Err(InputError::Format {
            file: dir.to_path_buf(),
            reason: "no frame could be read".into(),
        });
    };
    Ok(MosaicInputs {
        poses,
        camera,
        calibration: super::CameraPrior::PixelSize,
        frame,
        left_out: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_sort_by_the_numbers_in_their_names() {
        let mut names: Vec<PathBuf> = ["10.tif", "2.tif", "1.tif", "a10.tif", "a9.tif"]
            .iter()
            .map(PathBuf::from)
            .collect();
        names.sort_by_key(|p| natural_key(p));
        let got: Vec<String> = names.iter().map(|p| p.display().to_string()).collect();
        assert_eq!(got, ["1.tif", "2.tif", "10.tif", "a9.tif", "a10.tif"]);
    }
}
