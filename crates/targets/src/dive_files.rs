//! What the counts take from the dive folder (`docs/dive-format.md` describes its files): the camera
//! (`camera.toml`), the smoothed navigation (`nav.csv`), the log's down-camera images, the mosaic
//! (`mosaic.json` and the GeoTIFF it names) and the simulator's truth (`truth/`), in the shapes the
//! counts use. Every file is named and parsed by [`DiveFolder`], whose errors name the file, and the
//! line, column and field where one is at fault; this module only reshapes its rows.

use crate::error::DiveFileError;
use crate::geometry::{FramePose, V3};
use dive_io::DiveFolder;
use dive_io::folder::optional;
use mosaic::output::MosaicReport;
use std::path::{Path, PathBuf};
use types::CameraModel;

/// Reads `DIVE/camera.toml`.
pub fn read_camera(dive: &Path) -> Result<CameraModel, DiveFileError> {
    Ok(DiveFolder::new(dive).camera()?)
}

/// The principal point `(cx, cy)` of `DIVE/camera.toml`, px, read alone (the other fields may be
/// absent); `None` without a readable one.
pub fn read_principal_point(dive: &Path) -> Option<(f64, f64)> {
    #[derive(serde::Deserialize)]
    struct Principal {
        cx: f64,
        cy: f64,
    }
    dive_io::folder::read_toml::<Principal>(&DiveFolder::new(dive).camera_toml())
        .ok()
        .map(|p| (p.cx, p.cy))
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
    Ok(DiveFolder::new(dive).read_mosaic_json()?)
}

/// The mosaic's GeoTIFF: the path `mosaic.json` names (relative to the dive), else, for a dive folder
/// moved since it was mosaicked, its own `mosaic.tif`.
pub fn mosaic_geotiff(dive: &Path, geotiff: &Path) -> PathBuf {
    let folder = DiveFolder::new(dive);
    // `file` keeps an absolute path as it is.
    let tif = folder.file(geotiff);
    if tif.exists() { tif } else { folder.mosaic_tif() }
}

/// The mosaic raster at full resolution with its grid, read back from the GeoTIFF the mosaic step wrote.
pub struct MosaicRaster {
    /// Grey levels 0–255 as f32.
    pub gray: Vec<f32>,
    /// Pixels to count on: covered (alpha > 0) and, where the mosaic has a quality raster, drawn on
    /// measured relief ([`mosaic::quality`]): elsewhere a shell's position is a guess.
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
    let (w, h, gray, mut valid) = (raster.width, raster.height, raster.gray, raster.valid);
    if (w, h) != (report.grid.grid.width, report.grid.grid.height) {
        return Err(DiveFileError::file(
            &tif,
            "raster size differs from mosaic.json's grid",
        ));
    }
    if let Some(measured) = on_measured_relief(dive, &report, &tif, (w, h))? {
        for (v, m) in valid.iter_mut().zip(measured) {
            *v = *v && m;
        }
    }
    Ok(MosaicRaster { gray, valid, report })
}

/// Per pixel of the mosaic `tif` (`size` columns × rows), whether it was drawn on measured relief, from
/// the quality raster `mosaic.json` names ([`mosaic::quality`]); `None` for a mosaic without one (planar).
pub fn on_measured_relief(
    dive: &Path,
    report: &MosaicReport,
    tif: &Path,
    size: (usize, usize),
) -> Result<Option<Vec<bool>>, DiveFileError> {
    let Some(q) = &report.relief_quality else {
        return Ok(None);
    };
    // As the mosaic's: the path `mosaic.json` names, else beside the mosaic (a moved dive folder).
    let named = DiveFolder::new(dive).file(&q.raster);
    let path = if named.exists() {
        named
    } else {
        mosaic::quality::quality_beside(tif)
    };
    let quality = mosaic::truth_check::read_geotiff(&path).map_err(|e| DiveFileError::file(&path, e))?;
    if (quality.width, quality.height) != size {
        return Err(DiveFileError::file(
            &path,
            "raster size differs from the mosaic's",
        ));
    }
    Ok(Some(
        quality
            .gray
            .iter()
            .zip(&quality.valid)
            .map(|(&class, &drawn)| drawn && class == 0.0)
            .collect(),
    ))
}

/// The largest horizontal standard deviation of the navigation over the dive (`nav.csv`'s `std_x`,
/// `std_y`), m; `None` without a readable `nav.csv` or without a row.
pub fn read_nav_max_std(dive: &Path) -> Option<f64> {
    let rows = DiveFolder::new(dive).read_nav().ok()?;
    rows.iter().map(|r| r.std_x.max(r.std_y)).reduce(f64::max)
}

/// How far the mosaic's georeference may be off: 3σ of the navigation's horizontal uncertainty, the
/// largest over the dive (`nav.csv`'s `std_x`, `std_y`), within 5 cm – 3 m; 1 m without a readable
/// `nav.csv`.
pub fn offset_search_radius(dive: &Path) -> f64 {
    read_nav_max_std(dive).map_or(1.0, |s| (3.0 * s).clamp(0.05, 3.0))
}

/// Reads `truth/targets.csv` ({W}) as `[x, y, diameter_m]`; `None` without truth.
pub fn read_truth_targets(dive: &Path) -> Result<Option<Vec<[f64; 3]>>, DiveFileError> {
    let rows = optional(DiveFolder::new(dive).read_truth_targets())?;
    Ok(rows.map(|rows| rows.iter().map(|t| [t.x, t.y, t.diameter_m]).collect()))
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

/// Reads `DIVE/nav.csv` (yaw in degrees); level poses.
pub fn read_nav(dive: &Path) -> Result<NavTrack, DiveFileError> {
    let rows = DiveFolder::new(dive).read_nav()?;
    let mut rows: Vec<[f64; 7]> = rows
        .iter()
        .map(|r| [r.time, r.x, r.y, r.z, r.yaw_deg.to_radians(), 0.0, 0.0])
        .collect();
    rows.sort_by(|a, b| a[0].total_cmp(&b[0]));
    Ok(NavTrack { rows })
}

/// Reads the simulator's `truth/trajectory.csv` (radians); `None` without truth.
pub fn read_truth_track(dive: &Path) -> Result<Option<NavTrack>, DiveFileError> {
    let Some(rows) = optional(DiveFolder::new(dive).read_truth_trajectory())? else {
        return Ok(None);
    };
    let mut rows: Vec<[f64; 7]> = rows
        .iter()
        .map(|r| [r.time, r.x, r.y, r.z, r.yaw, r.pitch, r.roll])
        .collect();
    rows.sort_by(|a, b| a[0].total_cmp(&b[0]));
    Ok(Some(NavTrack { rows }))
}

/// Reads `truth/targets.csv` with depth (`x,y,z`, {W}); `None` without truth.
pub fn read_truth_3d(dive: &Path) -> Result<Option<Vec<V3>>, DiveFileError> {
    let rows = optional(DiveFolder::new(dive).read_truth_targets())?;
    Ok(rows.map(|rows| rows.iter().map(|t| [t.x, t.y, t.z]).collect()))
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

/// Reads `truth/target_views.csv` for `targets` true shells; `None` when the dive has none (a dive
/// simulated before it was written, or no truth). A row naming a shell outside `truth/targets.csv` is an
/// error naming its line.
pub fn read_truth_views(dive: &Path, targets: usize) -> Result<Option<TruthViews>, DiveFileError> {
    let folder = DiveFolder::new(dive);
    let Some(rows) = optional(folder.read_target_views())? else {
        return Ok(None);
    };
    let mut whole = vec![Vec::new(); targets];
    for (k, r) in rows.iter().enumerate() {
        if r.target >= targets {
            return Err(DiveFileError::File {
                path: folder.truth_target_views_csv(),
                reason: format!(
                    "line {}: target {} is not a row of truth/targets.csv ({targets} shells)",
                    k + 2,
                    r.target
                ),
            });
        }
        if r.visible_fraction >= 1.0 {
            whole[r.target].push((r.time, r.range_m));
        }
    }
    Ok(Some(TruthViews { whole }))
}
