//! The dive folder's files the counts read, each in one reader (`docs/dive-format.md` describes them):
//! the camera (`camera.toml`), the smoothed navigation (`nav.csv`), the log's down-camera images, the
//! mosaic (`mosaic.json` and the GeoTIFF it names) and the simulator's truth (`truth/`). The errors name
//! the file, and the line and column where one is at fault. The counts' own products are written, and
//! read back, beside the types they hold ([`crate::mosaic_count`], [`crate::multiview`]).

use crate::error::DiveFileError;
use crate::geometry::{FramePose, V3};
use mosaic::output::MosaicReport;
use std::path::{Path, PathBuf};
use types::CameraModel;

/// The smoothed navigation's file name.
pub const NAV: &str = "nav.csv";
/// The camera's file name.
pub const CAMERA: &str = "camera.toml";
/// The mosaic's description.
pub const MOSAIC_JSON: &str = "mosaic.json";
/// The mosaic's GeoTIFF, when `mosaic.json`'s path does not lead to it (a dive folder moved since).
pub const MOSAIC_TIF: &str = "mosaic.tif";
/// The folder of the simulator's truth.
pub const TRUTH: &str = "truth";

/// Reads `DIVE/camera.toml`.
pub fn read_camera(dive: &Path) -> Result<CameraModel, DiveFileError> {
    let path = dive.join(CAMERA);
    let text = std::fs::read_to_string(&path).map_err(|e| DiveFileError::file(&path, e))?;
    toml::from_str(&text).map_err(|e| DiveFileError::file(&path, e))
}

/// The principal point `(cx, cy)` of `DIVE/camera.toml`, px, read alone (the other fields may be
/// absent); `None` without a readable one.
pub fn read_principal_point(dive: &Path) -> Option<(f64, f64)> {
    #[derive(serde::Deserialize)]
    struct Principal {
        cx: f64,
        cy: f64,
    }
    let text = std::fs::read_to_string(dive.join(CAMERA)).ok()?;
    toml::from_str::<Principal>(&text).ok().map(|p| (p.cx, p.cy))
}

/// The down camera's image events of the dive log (an event without a camera name is the down
/// camera's), in time order.
pub fn read_down_images(dive: &Path) -> Result<Vec<types::ImageEvent>, DiveFileError> {
    let reader = dive_io::DiveReader::open(dive)?;
    let mut events = Vec::new();
    for m in reader.messages_on(&["image"])? {
        if let types::Message::Image(e) = m?
            && (e.camera == "down" || e.camera.is_empty())
        {
            events.push(e);
        }
    }
    events.sort_by(|a, b| a.time.total_cmp(&b.time));
    Ok(events)
}

/// One frame as grey levels 0–255; an error when its size is not the camera's.
pub fn read_frame_gray(path: &Path, camera: &CameraModel) -> Result<Vec<f32>, DiveFileError> {
    let img = image::open(path)
        .map_err(|x| DiveFileError::file(path, x))?
        .into_luma8();
    if (img.width(), img.height()) != (camera.width, camera.height) {
        return Err(DiveFileError::file(
            path,
            format!(
                "{} × {} but camera.toml says {} × {}",
                img.width(),
                img.height(),
                camera.width,
                camera.height
            ),
        ));
    }
    Ok(img.as_raw().iter().map(|&v| f32::from(v)).collect())
}

/// Reads `DIVE/mosaic.json`.
pub fn read_mosaic_report(dive: &Path) -> Result<MosaicReport, DiveFileError> {
    let path = dive.join(MOSAIC_JSON);
    let text = std::fs::read_to_string(&path).map_err(|e| DiveFileError::file(&path, e))?;
    serde_json::from_str(&text).map_err(|e| DiveFileError::file(&path, e))
}

/// The mosaic's GeoTIFF: the path `mosaic.json` names (relative to the dive), else, for a dive folder
/// moved since it was mosaicked, its own `mosaic.tif`.
pub fn mosaic_geotiff(dive: &Path, geotiff: &Path) -> PathBuf {
    let tif = if geotiff.is_absolute() {
        geotiff.to_path_buf()
    } else {
        dive.join(geotiff)
    };
    if tif.exists() { tif } else { dive.join(MOSAIC_TIF) }
}

/// The mosaic raster at full resolution with its grid, read back from the GeoTIFF the mosaic step wrote.
pub struct MosaicRaster {
    /// Grey levels 0–255 as f32.
    pub gray: Vec<f32>,
    /// Covered pixels (alpha > 0).
    pub valid: Vec<bool>,
    /// The products' description (`mosaic.json`).
    pub report: MosaicReport,
}

/// Reads `DIVE/mosaic.json` and the full-resolution first image of the GeoTIFF it names.
pub fn read_mosaic(dive: &Path) -> Result<MosaicRaster, DiveFileError> {
    let report = read_mosaic_report(dive)?;
    let tif = mosaic_geotiff(dive, &report.geotiff);
    // The same reader the geometry check uses (8-bit grey, optionally with alpha, and its georeference).
    let raster = mosaic::truth_check::read_geotiff(&tif).map_err(|e| DiveFileError::file(&tif, e))?;
    let (w, h, gray, valid) = (raster.width, raster.height, raster.gray, raster.valid);
    if (w, h) != (report.grid.grid.width, report.grid.grid.height) {
        return Err(DiveFileError::file(
            &tif,
            "raster size differs from mosaic.json's grid",
        ));
    }
    Ok(MosaicRaster { gray, valid, report })
}

/// The largest horizontal standard deviation of the navigation over the dive (`nav.csv`'s `std_x`,
/// `std_y`, whichever it has; values that are not finite numbers skipped), m; `None` without `nav.csv`
/// or without a value.
pub fn read_nav_max_std(dive: &Path) -> Option<f64> {
    let mut rdr = csv::Reader::from_path(dive.join(NAV)).ok()?;
    let headers = rdr.headers().cloned().ok()?;
    let cols: Vec<usize> = ["std_x", "std_y"]
        .iter()
        .filter_map(|n| headers.iter().position(|h| h == *n))
        .collect();
    let mut worst: Option<f64> = None;
    for rec in rdr.records().flatten() {
        for &c in &cols {
            if let Some(v) = rec
                .get(c)
                .and_then(|s| s.trim().parse::<f64>().ok())
                .filter(|v| v.is_finite())
            {
                worst = Some(worst.map_or(v, |w: f64| w.max(v)));
            }
        }
    }
    worst
}

/// How far the mosaic's georeference may be off: 3σ of the navigation's horizontal uncertainty, the
/// largest over the dive (`nav.csv`'s `std_x`, `std_y`), within 5 cm – 3 m; 1 m without `nav.csv`.
pub fn offset_search_radius(dive: &Path) -> f64 {
    read_nav_max_std(dive).map_or(1.0, |s| (3.0 * s).clamp(0.05, 3.0))
}

/// Reads `truth/targets.csv` (`x,y,z,diameter_m`, {W}) as `[x, y, diameter_m]`; `None` without truth.
pub fn read_truth_targets(dive: &Path) -> Result<Option<Vec<[f64; 3]>>, DiveFileError> {
    let path = dive.join(TRUTH).join("targets.csv");
    if !path.exists() {
        return Ok(None);
    }
    let mut rdr = csv::Reader::from_path(&path).map_err(|e| DiveFileError::file(&path, e))?;
    let headers = rdr.headers().map_err(|e| DiveFileError::file(&path, e))?.clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| DiveFileError::file(&path, format!("no `{name}` column")))
    };
    let (cx, cy, cd) = (col("x")?, col("y")?, col("diameter_m")?);
    let mut out = Vec::new();
    for (line, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| DiveFileError::file(&path, e))?;
        let num = |c: usize| -> Result<f64, DiveFileError> {
            rec.get(c)
                .and_then(|s| s.trim().parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    DiveFileError::file(
                        &path,
                        format!("line {}: column {} is not a number", line + 2, c + 1),
                    )
                })
        };
        out.push([num(cx)?, num(cy)?, num(cd)?]);
    }
    Ok(Some(out))
}

/// A pose track (the smoothed navigation, or the simulator's truth), interpolated linearly (angles on
/// the circle).
pub struct NavTrack {
    /// time, north, east, down, yaw, pitch, roll.
    rows: Vec<[f64; 7]>,
}

impl NavTrack {
    /// The pose at `t`, `None` outside the track.
    pub fn at(&self, t: f64) -> Option<FramePose> {
        let r = &self.rows;
        if r.is_empty() || t < r[0][0] || t > r[r.len() - 1][0] {
            return None;
        }
        let k = r.partition_point(|x| x[0] <= t).clamp(1, r.len() - 1);
        let (a, b) = (r[k - 1], r[k]);
        let f = if b[0] > a[0] {
            (t - a[0]) / (b[0] - a[0])
        } else {
            0.0
        };
        let lerp = |i: usize| a[i] + f * (b[i] - a[i]);
        let angle = |i: usize| {
            let d =
                (b[i] - a[i] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            a[i] + f * d
        };
        Some(FramePose {
            time: t,
            position: [lerp(1), lerp(2), lerp(3)],
            yaw: angle(4),
            pitch: angle(5),
            roll: angle(6),
        })
    }
}

/// The named numeric columns of a CSV file, row by row; the error names the file, the line and the column.
fn read_columns<const N: usize>(path: &Path, names: [&str; N]) -> Result<Vec<[f64; N]>, DiveFileError> {
    let err = |reason: String| DiveFileError::File {
        path: path.to_path_buf(),
        reason,
    };
    let mut rdr = csv::Reader::from_path(path).map_err(|e| err(e.to_string()))?;
    let headers = rdr.headers().map_err(|e| err(e.to_string()))?.clone();
    let cols: Vec<usize> = names
        .iter()
        .map(|n| {
            headers
                .iter()
                .position(|h| h == *n)
                .ok_or_else(|| err(format!("no `{n}` column")))
        })
        .collect::<Result<_, _>>()?;
    let mut rows = Vec::new();
    for (line, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| err(e.to_string()))?;
        let mut row = [0.0; N];
        for (k, &c) in cols.iter().enumerate() {
            row[k] = rec
                .get(c)
                .and_then(|s| s.trim().parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(format!(
                        "line {}: column `{}` is not a number",
                        line + 2,
                        &headers[c]
                    ))
                })?;
        }
        rows.push(row);
    }
    Ok(rows)
}

/// Reads `nav.csv` (`time,x,y,z,yaw`, yaw in degrees); level poses.
pub fn read_nav(path: &Path) -> Result<NavTrack, DiveFileError> {
    let rows = read_columns(path, ["time", "x", "y", "z", "yaw"])?;
    let mut rows: Vec<[f64; 7]> = rows
        .iter()
        .map(|r| [r[0], r[1], r[2], r[3], r[4].to_radians(), 0.0, 0.0])
        .collect();
    rows.sort_by(|a, b| a[0].total_cmp(&b[0]));
    Ok(NavTrack { rows })
}

/// Reads the simulator's `truth/trajectory.csv` (`time,x,y,z,roll,pitch,yaw`, radians); `None` without
/// truth.
pub fn read_truth_track(dive: &Path) -> Result<Option<NavTrack>, DiveFileError> {
    let path = dive.join(TRUTH).join("trajectory.csv");
    if !path.exists() {
        return Ok(None);
    }
    let rows = read_columns(&path, ["time", "x", "y", "z", "yaw", "pitch", "roll"])?;
    let mut rows: Vec<[f64; 7]> = rows;
    rows.sort_by(|a, b| a[0].total_cmp(&b[0]));
    Ok(Some(NavTrack { rows }))
}

/// Reads `truth/targets.csv` with depth (`x,y,z`, {W}); `None` without truth.
pub fn read_truth_3d(dive: &Path) -> Result<Option<Vec<V3>>, DiveFileError> {
    let path = dive.join(TRUTH).join("targets.csv");
    if !path.exists() {
        return Ok(None);
    }
    read_columns(&path, ["x", "y", "z"]).map(Some)
}

/// The simulator's record of which pictures saw each true shell whole (`truth/target_views.csv`, see
/// `sim::target_views`): inside the image and not hidden behind the relief, every point of its outline.
/// A camera over a boulder's top does not see the sediment at the boulder's foot on its far side, though
/// the shells there are inside its field of view.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TruthViews {
    /// Per row of `truth/targets.csv`: (picture time s, range m) of the pictures that saw it whole.
    pub whole: Vec<Vec<(f64, f64)>>,
}

/// Reads `truth/target_views.csv` (`time,target,range_m,visible_fraction`; other columns ignored) for
/// `targets` true shells; `None` when the dive has none (a dive simulated before it was written, or no
/// truth). A row naming a shell outside `truth/targets.csv` is an error naming its line.
pub fn read_truth_views(dive: &Path, targets: usize) -> Result<Option<TruthViews>, DiveFileError> {
    let path = dive.join(TRUTH).join("target_views.csv");
    if !path.exists() {
        return Ok(None);
    }
    let rows = read_columns(&path, ["time", "target", "range_m", "visible_fraction"])?;
    let mut whole = vec![Vec::new(); targets];
    for (line, r) in rows.iter().enumerate() {
        let k = r[1] as usize;
        if r[1] < 0.0 || r[1].fract() != 0.0 || k >= targets {
            return Err(DiveFileError::File {
                path,
                reason: format!(
                    "line {}: target {} is not a row of truth/targets.csv ({targets} shells)",
                    line + 2,
                    r[1]
                ),
            });
        }
        if r[3] >= 1.0 {
            whole[k].push((r[0], r[2]));
        }
    }
    Ok(Some(TruthViews { whole }))
}
