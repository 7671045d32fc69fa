//! Images without navigation: a folder of frames (natural name order) or an `images.csv` without
//! `nav.csv`. The frames are chained ([`super::chain`]) into a layout in the first frame's axes, and that
//! layout becomes each frame's pose prior, weak and growing with the distance chained, so that the same
//! pipeline as with navigation (pairs from the layout's footprints, global alignment, bundle
//! adjustment, height map, blend, products) refines it, and the loops it finds hold the chain's drift.
//!
//! Key decision: the mosaic is in a local engineering frame {L}: north = the first frame's image up,
//! east = its image right, origin at its centre, in metres when the scale is known (`--gsd`, or
//! `--altitude` with the camera) and in the first frame's pixels otherwise. The pipeline's stages are
//! tuned in metres (2 cm height-map cells, 15 cm levelling), so an unknown scale is carried as a nominal
//! [`NOMINAL_PIXEL_M`] per pixel, a typical survey's, and the products say pixels.

use super::chain::{Chain, ChainLink, chain};
use super::user::read_camera;
use super::{CameraPrior, CameraSource, InputError, MosaicInputs};
use crate::register::{RegisterConfig, camera_matrix};
use crate::{ImagePlacement, PoseInput};
use dive_io::folder::CsvTable;
use nalgebra::Matrix3;
use std::path::{Path, PathBuf};
use types::{CameraModel, Geodetic};

/// Ground size of a pixel assumed when the scale is unknown, m: a survey camera's millimetre, so that
/// the stages tuned in metres see the sizes they are tuned for; the products then state pixels.
pub const NOMINAL_PIXEL_M: f64 = 1e-3;

/// σ of a frame's position prior per metre chained from the first frame: the chain's drift, a few per
/// cent of the distance (the registration's own `relative_drift` for navigation), so that a loop
/// found later pulls the frames far along the chain and the first frame holds the gauge.
const DRIFT_PER_M: f64 = 0.05;

/// σ of a frame's heading prior per link chained, radians (half a degree a link).
const DRIFT_YAW_PER_LINK: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// σ of the first frame's position (in its own pixels) and heading: it fixes the gauge.
const ROOT_SIGMA_PX: f64 = 1.0;
/// See [`ROOT_SIGMA_PX`], radians.
const ROOT_SIGMA_YAW: f64 = 1e-3;

/// σ of a camera's height above the bottom from the scale, relative (the chain's scale changes are
/// the altitude's; a given altitude or pixel size is good to a few per cent).
const ALTITUDE_SIGMA_REL: f64 = 0.05;

/// σ of a camera's depth, m: no depth is known, the heights above the bottom place the cameras.
const UNKNOWN_DEPTH_SIGMA_M: f64 = 1.0;

/// Where the local frame {L} sits on the carrier the products are planned on (the pipeline plans a UTM
/// grid): on the central meridian of UTM zone 31 at 1° N, where the grid's convergence is 0 and its
/// scale constant to 1e-10 over kilometres, so that {L} maps to the grid by a pure scale and shift
/// ([`super::super::local_frame`] writes the GeoTIFF in {L} itself).
pub const CARRIER_ORIGIN: Geodetic = Geodetic {
    latitude_deg: 1.0,
    longitude_deg: 3.0,
    height_m: 0.0,
};

/// The carrier grid's scale (UTM's on its central meridian): a grid of `r · CARRIER_GRID_SCALE` UTM
/// metres a pixel has pixels of `r` metres in {L}.
pub const CARRIER_GRID_SCALE: f64 = 0.9996;

/// What sets the mosaic's scale.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Scale {
    /// Ground metres per pixel at the first frames' altitude (`--gsd`).
    Gsd(f64),
    /// The camera's height above the bottom, m (`--altitude`), with the camera's focal length.
    Altitude(f64),
    /// Unknown: the mosaic is in pixels of the first frame ([`NOMINAL_PIXEL_M`] internally).
    Pixels,
}

impl Scale {
    /// Ground metres per pixel for `camera` (the nominal one when unknown).
    pub fn pixel_m(&self, camera: &CameraModel) -> f64 {
        match *self {
            Scale::Gsd(g) => g,
            Scale::Altitude(a) => a / (0.5 * (camera.fx + camera.fy)),
            Scale::Pixels => NOMINAL_PIXEL_M,
        }
    }

    /// Whether the products are in metres.
    pub fn metric(&self) -> bool {
        !matches!(self, Scale::Pixels)
    }

    /// Checks a given value.
    fn check(&self, file: &Path) -> Result<(), InputError> {
        let bad = |what: &str, v: f64| InputError::Format {
            file: file.to_path_buf(),
            reason: format!("{what} = {v}: must be a positive number of metres"),
        };
        match *self {
            Scale::Gsd(g) if !(g.is_finite() && g > 0.0) => Err(bad("--gsd", g)),
            Scale::Altitude(a) if !(a.is_finite() && a > 0.0) => Err(bad("--altitude", a)),
            _ => Ok(()),
        }
    }
}

/// The layout the chain gave, for the report and for ground control.
#[derive(Debug, Clone)]
pub struct Layout {
    /// What set the scale.
    pub scale: Scale,
    /// Ground metres per pixel of the first frame (nominal when the scale is unknown).
    pub pixel_m: f64,
    /// The chain's links.
    pub links: Vec<ChainLink>,
    /// The frames the chain placed, in order (those of [`MosaicInputs::poses`]).
    pub files: Vec<PathBuf>,
}

/// The frames of an unnavigated input: a folder's image files (`.png`, `.jpg`, `.jpeg`, `.tif`,
/// `.tiff`, `.bmp`, any case) in natural name order, or an `images.csv`'s `file` column in its order
/// (paths relative to the CSV; `time` optional, seconds).
pub fn sequence_files(images: &Path) -> Result<Vec<(PathBuf, Option<f64>)>, InputError> {
    if images.is_dir() {
        let read = |source| InputError::Read {
            file: images.to_path_buf(),
            source,
        };
        let mut files = Vec::new();
        for entry in std::fs::read_dir(images).map_err(read)? {
            let path = entry.map_err(read)?.path();
            let ext = path
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase);
            if path.is_file()
                && matches!(
                    ext.as_deref(),
                    Some("png" | "jpg" | "jpeg" | "tif" | "tiff" | "bmp")
                )
            {
                files.push(path);
            }
        }
        files.sort_by_key(|p| super::frames::natural_key(p));
        return Ok(files.into_iter().map(|f| (f, None)).collect());
    }
    let table = CsvTable::read(images)?;
    let cf = table.require("file")?;
    let ct = table.column("time");
    let base = images.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for rec in table.records() {
        let rel = rec.cell(cf);
        if rel.is_empty() {
            return Err(InputError::Field {
                file: images.to_path_buf(),
                line: rec.line(),
                column: cf + 1,
                name: "file".into(),
                reason: "empty path".into(),
            });
        }
        let t = ct.map(|c| rec.number_at(c, "time")).transpose()?;
        out.push((base.join(rel), t));
    }
    Ok(out)
}

/// The poses of a sequence without navigation: its frames ([`sequence_files`]) chained into a layout
/// in {L}, each frame's place in it as a prior whose σ grows with the distance chained, the first frame
/// fixing the gauge; the camera from `camera` (a guessed one is held: with no navigation its focal length
/// is only the unit of the cameras' heights, [`CameraPrior::PixelSize`]); `scale` sets the metres.
/// Frames that cannot be read or chained are left out with the reason. `progress(done, total)` counts
/// the chained pairs.
pub fn unnavigated_inputs(
    images: &Path,
    camera: CameraSource<'_>,
    scale: Scale,
    register: &RegisterConfig,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(MosaicInputs, Layout), InputError> {
    scale.check(images)?;
    let seq = sequence_files(images)?;
    let mut left_out = Vec::new();
    let mut files = Vec::new();
    let mut times = Vec::new();
    for (k, (f, t)) in seq.into_iter().enumerate() {
        if f.is_file() {
            times.push(t.unwrap_or(k as f64));
            files.push(f);
        } else {
            left_out.push(format!("{}: no such file", f.display()));
        }
    }
    if files.is_empty() {
        return Err(InputError::Format {
            file: images.to_path_buf(),
            reason: "no image files".into(),
        });
    }
    let (camera, calibration) = match camera {
        CameraSource::File(toml) => (read_camera(toml)?.0, CameraPrior::Calibrated),
        CameraSource::FieldOfView(hfov) => {
            if !(hfov.is_finite() && hfov > 1.0 && hfov < 179.0) {
                return Err(InputError::Format {
                    file: images.to_path_buf(),
                    reason: format!("a horizontal field of view of {hfov}° is not a camera's"),
                });
            }
            let (w, h) = image::image_dimensions(&files[0]).map_err(|e| InputError::Format {
                file: files[0].clone(),
                reason: format!("reading its size for the camera: {e}"),
            })?;
            (CameraModel::from_fov(w, h, hfov), CameraPrior::PixelSize)
        }
    };
    let chained = chain(&files, &camera, register, progress);
    let pixel_m = scale.pixel_m(&camera);
    let poses = layout_poses(&chained, &files, &times, &camera, pixel_m);
    for (j, why) in &chained.left_out {
        left_out.push(format!("{}: {why}", files[*j].display()));
    }
    let kept: Vec<PathBuf> = poses.iter().map(|p| p.file.clone()).collect();
    Ok((
        MosaicInputs {
            poses,
            camera,
            calibration,
            frame: geo::LocalFrame::new(CARRIER_ORIGIN),
            left_out,
        },
        Layout {
            scale,
            pixel_m,
            links: chained.links,
            files: kept,
        },
    ))
}

/// The map from the first frame's undistorted pixels to {L} (north, east, m): image up is north, image
/// right east, the principal point the origin, `pixel_m` metres a pixel.
fn root_to_world(camera: &CameraModel, pixel_m: f64) -> Matrix3<f64> {
    Matrix3::new(
        0.0,
        -pixel_m,
        pixel_m * camera.cy,
        pixel_m,
        0.0,
        -pixel_m * camera.cx,
        0.0,
        0.0,
        1.0,
    )
}

/// The pose of a camera whose undistorted pixels map to {W} by the similarity `s`: the inverse of
/// [`crate::register::nav_similarity`] (yaw, altitude, position corrected for the camera's offset).
pub fn pose_of_similarity(s: &Matrix3<f64>, camera: &CameraModel) -> (f64, f64, f64, f64) {
    // Normalised camera coordinates → {W}: [[−a sinψ, −a cosψ, tn], [a cosψ, −a sinψ, te]].
    let m = s * camera_matrix(camera);
    let a = (m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)]).abs().sqrt();
    let yaw = (-m[(0, 0)]).atan2(m[(1, 0)]);
    let (sn, cs) = yaw.sin_cos();
    let (ox, oy) = (camera.offset_m[0], camera.offset_m[1]);
    let north = m[(0, 2)] - (cs * ox - sn * oy);
    let east = m[(1, 2)] - (sn * ox + cs * oy);
    (north, east, yaw, a)
}

/// One prior per chained frame from the chain: its place in {L}, σ from the distance and the links
/// chained from the root.
fn layout_poses(
    chained: &Chain,
    files: &[PathBuf],
    times: &[f64],
    camera: &CameraModel,
    pixel_m: f64,
) -> Vec<PoseInput> {
    let root = root_to_world(camera, pixel_m);
    let n = files.len();
    // Distance and links from the root along the chain (parents come before children).
    let mut dist = vec![0.0f64; n];
    let mut hops = vec![0usize; n];
    let world: Vec<Option<Matrix3<f64>>> = chained.to_root.iter().map(|t| t.map(|t| root * t)).collect();
    let centre = |k: usize| world[k].map(|w| crate::homography::apply(&w, [camera.cx, camera.cy]));
    for l in &chained.links {
        if let (Some(a), Some(b)) = (centre(l.parent), centre(l.child)) {
            dist[l.child] = dist[l.parent] + (a[0] - b[0]).hypot(a[1] - b[1]);
            hops[l.child] = hops[l.parent] + 1;
        }
    }
    // The chain's scale drifts with the altitude; the given scale is the survey's typical frame's.
    let mut alts: Vec<f64> = world
        .iter()
        .flatten()
        .map(|w| pose_of_similarity(w, camera).3)
        .collect();
    alts.sort_by(f64::total_cmp);
    let typical = 0.5 * (camera.fx + camera.fy) * pixel_m;
    let norm = alts.get(alts.len() / 2).map_or(1.0, |m| typical / m);
    let mut poses = Vec::new();
    for k in 0..n {
        let Some(w) = world[k] else { continue };
        let (north, east, yaw, a) = pose_of_similarity(&w, camera);
        let sigma = (ROOT_SIGMA_PX * pixel_m).max(DRIFT_PER_M * dist[k] * norm);
        let altitude_m = a * norm;
        poses.push(PoseInput {
            file: files[k].clone(),
            time: times[k],
            north: north * norm,
            east: east * norm,
            yaw_rad: types::wrap_angle(yaw),
            altitude_m,
            sigma_altitude: ALTITUDE_SIGMA_REL * altitude_m,
            sigma_north: sigma,
            sigma_east: sigma,
            sigma_yaw: (ROOT_SIGMA_YAW.max(DRIFT_YAW_PER_LINK * hops[k] as f64)).min(std::f64::consts::PI),
            depth_m: 0.0,
            sigma_depth: UNKNOWN_DEPTH_SIGMA_M,
            roll_pitch_rad: [0.0; 2],
            dead_reckoning: [f64::NAN; 2],
        });
    }
    poses
}

/// Replaces the poses' priors by `placements` (the same images, e.g. a first run's result carried to
/// the map by ground control), keeping their σ: the layout a second run starts from.
pub fn reseed_from_placements(inputs: &mut MosaicInputs, placements: &[ImagePlacement]) {
    let camera = inputs.camera.clone();
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    for p in &mut inputs.poses {
        let Some(pl) = placements.iter().find(|q| q.file == p.file) else {
            continue;
        };
        // The similarity nearest the placement over the image's corners and centre.
        let pts: Vec<crate::homography::Correspondence> =
            [[0.0, 0.0], [w, 0.0], [0.0, h], [w, h], [camera.cx, camera.cy]]
                .iter()
                .map(|&b| crate::homography::Correspondence {
                    a: crate::homography::apply(&pl.image_to_world, b),
                    b,
                })
                .collect();
        if let Some((s, _)) = super::chain::similarity_b_to_a(&pts) {
            let (north, east, yaw, a) = pose_of_similarity(&s, &camera);
            p.north = north;
            p.east = east;
            p.yaw_rad = types::wrap_angle(yaw);
            p.altitude_m = a;
            p.sigma_altitude = ALTITUDE_SIGMA_REL * a;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::register::nav_similarity;

    #[test]
    fn a_pose_comes_back_from_its_similarity() {
        let camera = CameraModel {
            offset_m: [0.1, -0.05, 0.0],
            ..CameraModel::from_fov(640, 480, 50.0)
        };
        let pose = PoseInput {
            file: PathBuf::from("a.png"),
            time: 0.0,
            north: 3.0,
            east: -2.0,
            yaw_rad: 0.7,
            altitude_m: 1.8,
            sigma_altitude: f64::NAN,
            sigma_north: 1.0,
            sigma_east: 1.0,
            sigma_yaw: 1.0,
            depth_m: 0.0,
            sigma_depth: 1.0,
            roll_pitch_rad: [0.0; 2],
            dead_reckoning: [f64::NAN; 2],
        };
        let s = nav_similarity(&pose, &camera) * camera_matrix(&camera).try_inverse().unwrap();
        let (n, e, yaw, a) = pose_of_similarity(&s, &camera);
        assert!((n - 3.0).abs() < 1e-12 && (e + 2.0).abs() < 1e-12, "{n} {e}");
        assert!((yaw - 0.7).abs() < 1e-12 && (a - 1.8).abs() < 1e-12, "{yaw} {a}");
        // The root frame: image up north, right east, principal point at the origin.
        let root = root_to_world(&camera, 0.002);
        let (n, e, yaw, a) = pose_of_similarity(&root, &camera);
        let c = camera.offset_m;
        assert!(
            (n + c[0]).abs() < 1e-12 && (e + c[1]).abs() < 1e-12 && yaw.abs() < 1e-12,
            "{n} {e} {yaw}"
        );
        assert!((a - 0.002 * camera.fx).abs() < 1e-12);
    }
}
