//! Ground control for images without navigation: `gcps.csv`, in the spirit of ODM's `gcp_list.txt`, one
//! control point a line: the image, the point's pixel in it, its map position and σ. Three or more tie
//! the chained layout to the map.
//!
//! ```text
//! image,x,y,easting,northing,epsg,sigma     # WGS 84 / UTM (EPSG 326zz / 327zz), m
//! image,x,y,latitude,longitude,sigma        # WGS 84, degrees
//! image,x,y,easting,northing,sigma          # no epsg: the site's own local frame, m
//! ```
//!
//! Key decision: the control enters as a weighted similarity (weights 1/σ²), not as observations of the
//! adjustment, because the registration's global alignment and bundle adjustment take priors on each
//! camera's position and heading only, and a control point is a pixel of an image, not its centre. The
//! similarity is fitted to the chained layout before the pipeline runs (so every stage works in the map
//! frame), and again to the pipeline's placements after it: when the adjusted layout moved off the
//! control by more than a quarter of the control's σ, the pipeline runs once more from the adjusted layout
//! carried onto the map (`pipeline::control::run_with_control`).

use super::unnavigated::{CARRIER_ORIGIN, pose_of_similarity};
use super::{InputError, MosaicInputs};
use crate::ImagePlacement;
use crate::register::{camera_matrix, nav_similarity};
use dive_io::folder::CsvTable;
use nalgebra::Matrix3;
use std::path::{Path, PathBuf};
use types::{CameraModel, Geodetic};

/// σ of a control point when `gcps.csv` has no `sigma` column, m.
pub const DEFAULT_SIGMA_M: f64 = 0.05;

/// One control point.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlPoint {
    /// The image it is marked in.
    pub file: PathBuf,
    /// Its line in `gcps.csv`.
    pub line: u64,
    /// Its pixel in the stored image (distortion and all), x right, y down.
    pub pixel: [f64; 2],
    /// Its position, north and east in the control's frame ([`Control::frame`]), m.
    pub target: [f64; 2],
    /// σ of that position, m.
    pub sigma_m: f64,
}

/// A control file read: the points, and the frame their targets are in.
#[derive(Debug, Clone)]
pub struct Control {
    /// The points.
    pub points: Vec<ControlPoint>,
    /// The local frame the targets are in: at the points' mean for map coordinates, the carrier's
    /// ([`CARRIER_ORIGIN`]) for the site's own local coordinates.
    pub frame: geo::LocalFrame,
    /// Whether the targets are on the map (UTM or geodetic), not the site's own frame.
    pub georeferenced: bool,
    /// The file.
    pub file: PathBuf,
}

/// Reads `gcps.csv`; `image` names are matched against `files` (as given, relative to the CSV, or by
/// file name). Every error names the file, the line and the column.
pub fn read_gcps(path: &Path, files: &[PathBuf]) -> Result<Control, InputError> {
    let t = CsvTable::read(path)?;
    let (ci, cx, cy) = (t.require("image")?, t.require("x")?, t.require("y")?);
    let cs = t.column("sigma");
    let kind = match (
        t.column("easting").zip(t.column("northing")),
        t.column("latitude").zip(t.column("longitude")),
    ) {
        (Some(_), Some(_)) => {
            return Err(InputError::Line {
                file: path.to_path_buf(),
                line: 1,
                reason: "give either easting,northing or latitude,longitude columns, not both".into(),
            });
        }
        (Some(en), None) => Kind::Projected(en, t.column("epsg")),
        (None, Some(ll)) => Kind::Geodetic(ll),
        (None, None) => {
            return Err(InputError::Line {
                file: path.to_path_buf(),
                line: 1,
                reason:
                    "no position columns: give easting,northing (with epsg for UTM) or latitude,longitude"
                        .into(),
            });
        }
    };
    let base = path.parent().unwrap_or(Path::new("."));
    let field = |line, column: usize, name: &str, reason: String| InputError::Field {
        file: path.to_path_buf(),
        line,
        column: column + 1,
        name: name.into(),
        reason,
    };
    enum Pos {
        Geo(Geodetic),
        Local([f64; 2]),
    }
    let mut raw = Vec::new();
    for rec in t.records() {
        let line = rec.line();
        let name = rec.cell(ci);
        let file = files
            .iter()
            .find(|f| {
                f.as_path() == Path::new(name)
                    || f.as_path() == base.join(name)
                    || f.file_name().is_some_and(|n| n == std::ffi::OsStr::new(name))
            })
            .ok_or_else(|| {
                field(
                    line,
                    ci,
                    "image",
                    format!("`{name}` is none of the {} images of the sequence", files.len()),
                )
            })?;
        let x = rec.number_at(cx, "x")?;
        let y = rec.number_at(cy, "y")?;
        let sigma = match cs {
            Some(c) => rec.number_at(c, "sigma")?,
            None => DEFAULT_SIGMA_M,
        };
        if sigma <= 0.0 {
            return Err(field(
                line,
                cs.unwrap_or(0),
                "sigma",
                format!("{sigma} m: σ must be positive"),
            ));
        }
        let pos = match kind {
            Kind::Geodetic((clat, clon)) => {
                let (lat, lon) = (
                    rec.number_at(clat, "latitude")?,
                    rec.number_at(clon, "longitude")?,
                );
                if !(-90.0..=90.0).contains(&lat) {
                    return Err(field(line, clat, "latitude", format!("{lat}° is out of range")));
                }
                if !(-180.0..=180.0).contains(&lon) {
                    return Err(field(line, clon, "longitude", format!("{lon}° is out of range")));
                }
                Pos::Geo(Geodetic {
                    latitude_deg: lat,
                    longitude_deg: lon,
                    height_m: 0.0,
                })
            }
            Kind::Projected((ce, cn), epsg) => {
                let (e, n) = (rec.number_at(ce, "easting")?, rec.number_at(cn, "northing")?);
                match epsg {
                    None => Pos::Local([n, e]),
                    Some(c) => {
                        let code = rec.number_at(c, "epsg")?;
                        let (zone, north) = match code as u32 {
                            z @ 32601..=32660 if code.fract() == 0.0 => ((z - 32600) as u8, true),
                            z @ 32701..=32760 if code.fract() == 0.0 => ((z - 32700) as u8, false),
                            _ => {
                                return Err(field(
                                    line,
                                    c,
                                    "epsg",
                                    format!("{code}: a WGS 84 / UTM code (326zz or 327zz) is read"),
                                ));
                            }
                        };
                        let g = geo::from_utm(&geo::Utm {
                            zone,
                            north,
                            easting_m: e,
                            northing_m: n,
                        })
                        .map_err(|err| field(line, ce, "easting", format!("not a UTM position: {err}")))?;
                        Pos::Geo(g)
                    }
                }
            }
        };
        raw.push((file.clone(), line, [x, y], pos, sigma));
    }
    if raw.is_empty() {
        return Err(InputError::Format {
            file: path.to_path_buf(),
            reason: "no control points".into(),
        });
    }
    let georeferenced = matches!(raw[0].3, Pos::Geo(_));
    let frame = if georeferenced {
        // At the points' mean: the local frame the pipeline works in is then centred on the site.
        let (mut lat, mut lon) = (0.0, 0.0);
        for r in &raw {
            if let Pos::Geo(g) = &r.3 {
                lat += g.latitude_deg;
                lon += g.longitude_deg;
            }
        }
        let k = raw.len() as f64;
        geo::LocalFrame::new(Geodetic {
            latitude_deg: lat / k,
            longitude_deg: lon / k,
            height_m: 0.0,
        })
    } else {
        geo::LocalFrame::new(CARRIER_ORIGIN)
    };
    let points = raw
        .into_iter()
        .map(|(file, line, pixel, pos, sigma_m)| {
            let target = match pos {
                Pos::Geo(g) => {
                    let ned = frame.to_ned(&g);
                    [ned[0], ned[1]]
                }
                Pos::Local(ne) => ne,
            };
            ControlPoint {
                file,
                line,
                pixel,
                target,
                sigma_m,
            }
        })
        .collect();
    Ok(Control {
        points,
        frame,
        georeferenced,
        file: path.to_path_buf(),
    })
}

/// The kind of position columns.
#[derive(Clone, Copy)]
enum Kind {
    /// easting, northing column and the optional epsg column.
    Projected((usize, usize), Option<usize>),
    /// latitude, longitude columns.
    Geodetic((usize, usize)),
}

/// What the control says of a layout.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ControlFit {
    /// Points used.
    pub points: usize,
    /// Scale of the similarity layout → map (1: the layout's scale was right).
    pub scale: f64,
    /// Its rotation, degrees.
    pub rotation_deg: f64,
    /// RMS of the points' residuals after the similarity, m.
    pub rms_m: f64,
    /// Largest residual, m.
    pub max_m: f64,
    /// Per point (its `gcps.csv` line), the residual north, east, m.
    pub residuals: Vec<(u64, [f64; 2])>,
}

/// The weighted least-squares similarity taking `from` to `to` (weights `w`), as a 3×3 matrix on
/// (north, east, 1); `None` with fewer than two distinct points.
fn weighted_similarity(from: &[[f64; 2]], to: &[[f64; 2]], w: &[f64]) -> Option<Matrix3<f64>> {
    let sw: f64 = w.iter().sum();
    if from.len() < 2 || sw <= 0.0 {
        return None;
    }
    let mean = |p: &[[f64; 2]]| {
        let s = p
            .iter()
            .zip(w)
            .fold([0.0, 0.0], |s, (q, wk)| [s[0] + wk * q[0], s[1] + wk * q[1]]);
        [s[0] / sw, s[1] / sw]
    };
    let (mf, mt) = (mean(from), mean(to));
    let (mut sxx, mut p, mut q) = (0.0, 0.0, 0.0);
    for ((f, t), wk) in from.iter().zip(to).zip(w) {
        let (x, y) = (f[0] - mf[0], f[1] - mf[1]);
        let (u, v) = (t[0] - mt[0], t[1] - mt[1]);
        sxx += wk * (x * x + y * y);
        p += wk * (x * u + y * v);
        q += wk * (x * v - y * u);
    }
    if sxx <= f64::EPSILON * sw {
        return None;
    }
    let (p, q) = (p / sxx, q / sxx);
    Some(Matrix3::new(
        p,
        -q,
        mt[0] - (p * mf[0] - q * mf[1]),
        q,
        p,
        mt[1] - (q * mf[0] + p * mf[1]),
        0.0,
        0.0,
        1.0,
    ))
}

/// A control point's undistorted pixel.
pub(crate) fn undistorted(camera: &CameraModel, pixel: [f64; 2]) -> [f64; 2] {
    let (xn, yn) = camera.unproject_normalised(pixel[0], pixel[1]);
    [camera.cx + camera.fx * xn, camera.cy + camera.fy * yn]
}

/// Fits the similarity taking the points where `to_world` places them to their targets.
fn fit(
    control: &Control,
    camera: &CameraModel,
    to_world: &dyn Fn(&Path) -> Option<Matrix3<f64>>,
) -> Result<(Matrix3<f64>, ControlFit), InputError> {
    let mut from = Vec::new();
    let mut to = Vec::new();
    let mut w = Vec::new();
    let mut lines = Vec::new();
    for p in &control.points {
        let Some(h) = to_world(&p.file) else { continue };
        from.push(crate::homography::apply(&h, undistorted(camera, p.pixel)));
        to.push(p.target);
        w.push(p.sigma_m.powi(-2));
        lines.push(p.line);
    }
    if from.len() < 3 {
        return Err(InputError::Format {
            file: control.file.clone(),
            reason: format!(
                "{} control points lie in images the mosaic placed; 3 or more are needed to tie it to the map",
                from.len()
            ),
        });
    }
    let t = weighted_similarity(&from, &to, &w).ok_or_else(|| InputError::Format {
        file: control.file.clone(),
        reason: "the control points coincide: no similarity fits them".into(),
    })?;
    let residuals: Vec<(u64, [f64; 2])> = from
        .iter()
        .zip(&to)
        .zip(lines)
        .map(|((f, t0), line)| {
            let m = crate::homography::apply(&t, *f);
            (line, [t0[0] - m[0], t0[1] - m[1]])
        })
        .collect();
    let sq: Vec<f64> = residuals.iter().map(|(_, r)| r[0].hypot(r[1])).collect();
    let rms_m = (sq.iter().map(|d| d * d).sum::<f64>() / sq.len() as f64).sqrt();
    Ok((
        t,
        ControlFit {
            points: from.len(),
            scale: t[(0, 0)].hypot(t[(1, 0)]),
            rotation_deg: t[(1, 0)].atan2(t[(0, 0)]).to_degrees(),
            rms_m,
            max_m: sq.iter().copied().fold(0.0, f64::max),
            residuals,
        },
    ))
}

/// Carries the inputs' layout onto the control's frame by the weighted similarity of the points
/// (each pose's similarity composed with it: position, heading, and the altitude by its scale), and
/// makes that frame the inputs'. Returns the fit of the layout before the move.
pub fn tie_to_control(inputs: &mut MosaicInputs, control: &Control) -> Result<ControlFit, InputError> {
    let camera = inputs.camera.clone();
    let k_inv = camera_matrix(&camera)
        .try_inverse()
        .unwrap_or_else(Matrix3::identity);
    let poses = inputs.poses.clone();
    let (t, report) = fit(control, &camera, &|f| {
        poses
            .iter()
            .find(|p| p.file == f)
            .map(|p| nav_similarity(p, &camera) * k_inv)
    })?;
    let scale = report.scale;
    for p in &mut inputs.poses {
        let s = t * nav_similarity(p, &camera) * k_inv;
        let (north, east, yaw, a) = pose_of_similarity(&s, &camera);
        p.north = north;
        p.east = east;
        p.yaw_rad = types::wrap_angle(yaw);
        p.altitude_m = a;
        p.sigma_altitude *= scale;
        p.sigma_north *= scale;
        p.sigma_east *= scale;
    }
    inputs.frame = control.frame.clone();
    Ok(report)
}

/// How the control tied the mosaic.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ControlReport {
    /// The chained layout against the control, before the pipeline.
    pub layout: ControlFit,
    /// The mosaic's placements against the control, after the last run (its residuals are the
    /// mosaic's: the similarity is not applied to them).
    pub mosaic: ControlFit,
    /// Runs of the pipeline (2: the first run's layout had moved off the control and was carried back).
    pub runs: usize,
}

/// The residuals of `placements` at the control points, before and after the best similarity: the
/// fit and the similarity.
pub fn placements_fit(
    placements: &[ImagePlacement],
    camera: &CameraModel,
    control: &Control,
) -> Result<(Matrix3<f64>, ControlFit, f64), InputError> {
    let to_world = |f: &Path| placements.iter().find(|p| p.file == f).map(|p| p.image_to_world);
    let (t, fit_) = fit(control, camera, &to_world)?;
    // How far the similarity moves the points: the misfit of the placements as they are.
    let mut moved: f64 = 0.0;
    for p in &control.points {
        if let Some(h) = to_world(&p.file) {
            let a = crate::homography::apply(&h, undistorted(camera, p.pixel));
            let b = crate::homography::apply(&t, a);
            moved = moved.max((a[0] - b[0]).hypot(a[1] - b[1]));
        }
    }
    Ok((t, fit_, moved))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_weighted_similarity_of_exact_points_is_exact() {
        let truth = Matrix3::new(1.1, -0.3, 5.0, 0.3, 1.1, -7.0, 0.0, 0.0, 1.0);
        let from = [[0.0, 0.0], [1.0, 0.0], [0.3, 2.0], [4.0, -1.0]];
        let to: Vec<[f64; 2]> = from
            .iter()
            .map(|&p| crate::homography::apply(&truth, p))
            .collect();
        let t = weighted_similarity(&from, &to, &[1.0, 4.0, 0.5, 2.0]).unwrap();
        assert!((t - truth).abs().max() < 1e-12, "{t}");
    }

    #[test]
    fn bad_control_names_the_file_line_and_column() {
        let dir = std::env::temp_dir().join(format!("inspecsub-gcps-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let files = vec![dir.join("a.png"), dir.join("b.png")];
        let p = dir.join("gcps.csv");
        std::fs::write(
            &p,
            "image,x,y,latitude,longitude,sigma\na.png,10,20,41.0,0.5,0.005\nc.png,1,2,41,0.5,0.005\n",
        )
        .unwrap();
        let e = read_gcps(&p, &files).unwrap_err().to_string();
        assert!(
            e.contains("gcps.csv") && e.contains("line 3") && e.contains("`image`") && e.contains("c.png"),
            "{e}"
        );
        std::fs::write(
            &p,
            "image,x,y,latitude,longitude,sigma\na.png,10,20,91.0,0.5,0.005\n",
        )
        .unwrap();
        let e = read_gcps(&p, &files).unwrap_err().to_string();
        assert!(
            e.contains("line 2") && e.contains("column 4") && e.contains("`latitude`"),
            "{e}"
        );
        std::fs::write(
            &p,
            "image,x,y,easting,northing,epsg\nb.png,10,20,300000,4500000,4326\n",
        )
        .unwrap();
        let e = read_gcps(&p, &files).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("`epsg`"), "{e}");
        std::fs::write(&p, "image,x,y,easting,northing,sigma\nb.png,10,20,1.5,2.5,-1\n").unwrap();
        let e = read_gcps(&p, &files).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("`sigma`"), "{e}");
        std::fs::write(&p, "image,x,y\nb.png,10,20\n").unwrap();
        let e = read_gcps(&p, &files).unwrap_err().to_string();
        assert!(e.contains("no position columns"), "{e}");
        std::fs::write(&p, "image,x,y,easting,northing\nb.png,10,abc,1.5,2.5\n").unwrap();
        let e = read_gcps(&p, &files).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("`y`"), "{e}");
        std::fs::write(&p, "image,x,y,easting,northing\nb.png,10,20,1.5,2.5\n").unwrap();
        let c = read_gcps(&p, &files).unwrap();
        assert!(
            !c.georeferenced && c.points[0].target == [2.5, 1.5] && c.points[0].sigma_m == DEFAULT_SIGMA_M
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
