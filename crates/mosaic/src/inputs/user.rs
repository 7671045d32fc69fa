//! The user-data inputs: `images.csv` (`time,file`), a geodetic `nav.csv` and `camera.toml`
//! (`docs/mosaic-inputs.md`).

use super::series::Series;
use super::{InputError, MosaicInputs};
use crate::PoseInput;
use dive_io::folder::CsvTable;
use std::path::Path;
use types::{CameraModel, Geodetic};

/// `camera.toml` of a user's own vehicle: OpenCV's pinhole and distortion, either by name (`fx`, `fy`,
/// `cx`, `cy`, `k1`, `k2`, `p1`, `p2`, `k3`) or as OpenCV's calibration writes them (`camera_matrix`, 3 × 3
/// by rows or 9 numbers, and `distortion_coefficients` `[k1, k2, p1, p2, k3]`; `image_width`,
/// `image_height` for `width`, `height`).
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraToml {
    #[serde(alias = "image_width")]
    width: u32,
    #[serde(alias = "image_height")]
    height: u32,
    fx: Option<f64>,
    fy: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    k1: Option<f64>,
    k2: Option<f64>,
    p1: Option<f64>,
    p2: Option<f64>,
    k3: Option<f64>,
    camera_matrix: Option<Matrix>,
    distortion_coefficients: Option<Vec<f64>>,
    #[serde(default)]
    mount_yaw_deg: f64,
}

/// OpenCV's camera matrix: three rows, or its nine numbers row by row (`cv::FileStorage`'s `data`).
#[derive(Debug, serde::Deserialize)]
#[serde(untagged)]
enum Matrix {
    Rows([[f64; 3]; 3]),
    Flat([f64; 9]),
}

impl Matrix {
    fn flat(&self) -> [f64; 9] {
        match self {
            Self::Rows(r) => std::array::from_fn(|k| r[k / 3][k % 3]),
            Self::Flat(f) => *f,
        }
    }
}

/// The 1-based line of `text` where `key` is set (its first `key =` or `key:`), 1 when not found.
fn line_of(text: &str, key: &str) -> u64 {
    text.lines()
        .position(|l| {
            l.trim_start()
                .strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with(['=', ':']))
        })
        .map_or(1, |k| k as u64 + 1)
}

/// (fx, fy, cx, cy) and [k1, k2, p1, p2, k3].
type Lens = ([f64; 4], [f64; 5]);
/// The key at fault and why (the caller adds the file and the line).
type KeyFault = (&'static str, String);

/// The intrinsics (fx, fy, cx, cy) and distortion [k1, k2, p1, p2, k3] of a parsed `camera.toml`, or
/// the key at fault and why.
fn intrinsics(uc: &CameraToml) -> Result<Lens, KeyFault> {
    let named = [uc.fx, uc.fy, uc.cx, uc.cy];
    let k = match &uc.camera_matrix {
        Some(m) => {
            if named.iter().any(Option::is_some) {
                return Err((
                    "camera_matrix",
                    "give either `camera_matrix` or fx, fy, cx, cy, not both".into(),
                ));
            }
            let m = m.flat();
            let expected_zero = [m[1], m[3], m[6], m[7]];
            if expected_zero.iter().any(|&v| v != 0.0) || m[8] != 1.0 {
                return Err((
                    "camera_matrix",
                    format!("{m:?} is not [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (skew is not modelled)"),
                ));
            }
            [m[0], m[4], m[2], m[5]]
        }
        None => {
            let names = ["fx", "fy", "cx", "cy"];
            let mut k = [0.0; 4];
            for ((v, name), out) in named.iter().zip(names).zip(&mut k) {
                *out = v.ok_or((name, format!("missing `{name}` (or give `camera_matrix`)")))?;
            }
            k
        }
    };
    let named = [uc.k1, uc.k2, uc.p1, uc.p2, uc.k3];
    let d = match &uc.distortion_coefficients {
        Some(c) => {
            if named.iter().any(Option::is_some) {
                return Err((
                    "distortion_coefficients",
                    "give either `distortion_coefficients` or k1, k2, p1, p2, k3, not both".into(),
                ));
            }
            if !(4..=14).contains(&c.len()) || c.iter().skip(5).any(|&v| v != 0.0) {
                return Err((
                    "distortion_coefficients",
                    format!(
                        "{c:?}: OpenCV's [k1, k2, p1, p2] or [k1, k2, p1, p2, k3] is modelled; the rational and \
                         thin-prism terms (coefficients 6 on) must be 0"
                    ),
                ));
            }
            std::array::from_fn(|i| c.get(i).copied().unwrap_or(0.0))
        }
        None => named.map(|v| v.unwrap_or(0.0)),
    };
    for (name, v) in [("fx", k[0]), ("fy", k[1])] {
        if !(v.is_finite() && v > 0.0) {
            let key = if uc.camera_matrix.is_some() {
                "camera_matrix"
            } else {
                name
            };
            return Err((
                key,
                format!("`{name}` must be a positive number of pixels, got {v}"),
            ));
        }
    }
    let names = ["k1", "k2", "p1", "p2", "k3"];
    if let Some((name, v)) = names.iter().zip(d).find(|(_, v)| !v.is_finite()) {
        return Err((name, format!("`{name}` = {v} is not a number")));
    }
    Ok((k, d))
}

/// The camera of `camera_toml`, and its mounting yaw on the vehicle, radians.
pub(super) fn read_camera(camera_toml: &Path) -> Result<(CameraModel, f64), InputError> {
    let text = std::fs::read_to_string(camera_toml).map_err(|source| InputError::Read {
        file: camera_toml.to_path_buf(),
        source,
    })?;
    // TOML's own errors name the line, the column and the key.
    let uc: CameraToml = toml::from_str(&text).map_err(|e| InputError::Format {
        file: camera_toml.to_path_buf(),
        reason: e.to_string(),
    })?;
    let at = |key: &str, reason: String| InputError::Line {
        file: camera_toml.to_path_buf(),
        line: line_of(&text, key),
        reason: format!("`{key}`: {reason}"),
    };
    let ([fx, fy, cx, cy], [k1, k2, p1, p2, k3]) = intrinsics(&uc).map_err(|(key, why)| at(key, why))?;
    if uc.width == 0 || uc.height == 0 {
        let key = if text.contains("image_width") {
            "image_width"
        } else {
            "width"
        };
        return Err(at(key, "width and height must be positive".into()));
    }
    let camera = CameraModel {
        width: uc.width,
        height: uc.height,
        fx,
        fy,
        cx,
        cy,
        k1,
        k2,
        p1,
        p2,
        k3,
        offset_m: [0.0; 3],
    };
    Ok((camera, uc.mount_yaw_deg.to_radians()))
}

/// Where the camera of a user's images comes from.
#[derive(Debug, Clone, Copy)]
pub enum CameraSource<'a> {
    /// Its calibration, `camera.toml`.
    File(&'a Path),
    /// Unknown: a distortion-free camera of this horizontal field of view, degrees, the size of the first
    /// image (the bundle adjustment estimates the focal length, [`crate::bundle::BundleConfig::estimate_focal`]).
    FieldOfView(f64),
}

/// The navigation of a user's `nav.csv` in the local frame of its first row, one [`Series`] per
/// quantity: north, east, yaw (+ the camera's mounting yaw), altitude, std_x, std_y, depth, roll, pitch.
fn read_navigation(nav_csv: &Path, mount_yaw: f64) -> Result<(geo::LocalFrame, [Series; 9]), InputError> {
    let nav = CsvTable::read(nav_csv)?;
    let req: Vec<usize> = ["time", "latitude", "longitude", "depth", "altitude", "yaw"]
        .iter()
        .map(|c| nav.require(c))
        .collect::<Result<_, _>>()?;
    let (c_roll, c_pitch, c_sx, c_sy) = (
        nav.column("roll"),
        nav.column("pitch"),
        nav.column("std_x"),
        nav.column("std_y"),
    );
    let mut frame: Option<geo::LocalFrame> = None;
    let mut s: Vec<Vec<(f64, f64)>> = vec![Vec::new(); 9];
    for rec in nav.records() {
        let line = rec.line();
        let num = |col: usize, name: &str| rec.number_at(col, name);
        let opt = |col: Option<usize>, name: &str| col.map(|c| num(c, name)).transpose();
        let t = num(req[0], "time")?;
        let lat = num(req[1], "latitude")?;
        let lon = num(req[2], "longitude")?;
        let depth = num(req[3], "depth")?;
        let alt = num(req[4], "altitude")?;
        let yaw = num(req[5], "yaw")?.to_radians();
        if !(-90.0..=90.0).contains(&lat) || !(-180.0..=180.0).contains(&lon) {
            return Err(InputError::Line {
                file: nav_csv.to_path_buf(),
                line,
                reason: format!("latitude {lat} / longitude {lon} out of range"),
            });
        }
        if alt <= 0.0 {
            return Err(InputError::Field {
                file: nav_csv.to_path_buf(),
                line,
                column: req[4] + 1,
                name: "altitude".into(),
                reason: format!("{alt} m is not above the bottom"),
            });
        }
        let roll = opt(c_roll, "roll")?.unwrap_or(0.0).to_radians();
        let pitch = opt(c_pitch, "pitch")?.unwrap_or(0.0).to_radians();
        let g = Geodetic {
            latitude_deg: lat,
            longitude_deg: lon,
            height_m: 0.0,
        };
        let f = frame.get_or_insert_with(|| geo::LocalFrame::new(g));
        let ned = f.to_ned(&g);
        s[0].push((t, ned[0]));
        s[1].push((t, ned[1]));
        s[2].push((t, yaw + mount_yaw));
        s[3].push((t, alt));
        s[4].push((t, opt(c_sx, "std_x")?.unwrap_or(0.5)));
        s[5].push((t, opt(c_sy, "std_y")?.unwrap_or(0.5)));
        s[6].push((t, depth));
        s[7].push((t, roll));
        s[8].push((t, pitch));
    }
    let frame = frame.ok_or_else(|| InputError::Format {
        file: nav_csv.to_path_buf(),
        reason: "no navigation rows".into(),
    })?;
    let series = std::array::from_fn(|k| Series::new(std::mem::take(&mut s[k]), k == 2 || k == 7 || k == 8));
    Ok((frame, series))
}

/// The poses of a user's images: `images.csv` rows (paths relative to the CSV) with the navigation
/// interpolated at their times; images outside the navigation's span or missing on disk are left out
/// with the reason.
pub fn user_inputs(
    images_csv: &Path,
    nav_csv: &Path,
    source: CameraSource<'_>,
) -> Result<MosaicInputs, InputError> {
    let (mut camera, mount_yaw) = match source {
        CameraSource::File(toml) => read_camera(toml)?,
        // Sized from the first image below.
        CameraSource::FieldOfView(hfov) => {
            if !(hfov.is_finite() && hfov > 1.0 && hfov < 179.0) {
                return Err(InputError::Format {
                    file: images_csv.to_path_buf(),
                    reason: format!("a horizontal field of view of {hfov}° is not a camera's"),
                });
            }
            (CameraModel::from_fov(0, 0, hfov), 0.0)
        }
    };
    let hfov = match source {
        CameraSource::FieldOfView(h) => Some(h),
        CameraSource::File(_) => None,
    };
    let (frame, [n, e, yaw, alt, sx, sy, depth, roll, pitch]) = read_navigation(nav_csv, mount_yaw)?;
    let images = CsvTable::read(images_csv)?;
    let (ct, cf) = (images.require("time")?, images.require("file")?);
    let base = images_csv.parent().unwrap_or(Path::new("."));
    let mut poses = Vec::new();
    let mut left_out = Vec::new();
    for rec in images.records() {
        let line = rec.line();
        let t = rec.number_at(ct, "time")?;
        let rel = rec.cell(cf);
        if rel.is_empty() {
            return Err(InputError::Field {
                file: images_csv.to_path_buf(),
                line,
                column: cf + 1,
                name: "file".into(),
                reason: "empty path".into(),
            });
        }
        let file = base.join(rel);
        let (Some(pn), Some(pe), Some(py), Some(pa)) = (n.at(t), e.at(t), yaw.at(t), alt.at(t)) else {
            let (t0, t1) = n.span().unwrap_or((0.0, 0.0));
            left_out.push(format!(
                "{} ({}: line {line}): time {t} s is outside the navigation's span {t0}–{t1} s",
                file.display(),
                images_csv.display()
            ));
            continue;
        };
        if !file.is_file() {
            left_out.push(format!(
                "{} ({}: line {line}): no such file",
                file.display(),
                images_csv.display()
            ));
            continue;
        }
        if let (Some(h), true) = (hfov, poses.is_empty()) {
            let (w, hh) = image::image_dimensions(&file).map_err(|e| InputError::Format {
                file: file.clone(),
                reason: format!("reading its size for the camera: {e}"),
            })?;
            camera = CameraModel::from_fov(w, hh, h);
        }
        poses.push(PoseInput {
            file,
            time: t,
            north: pn,
            east: pe,
            yaw_rad: types::wrap_angle(py),
            altitude_m: pa,
            sigma_north: sx.at(t).unwrap_or(0.5),
            sigma_east: sy.at(t).unwrap_or(0.5),
            sigma_yaw: 2f64.to_radians(),
            depth_m: depth.at(t).unwrap_or(f64::NAN),
            sigma_depth: 0.05,
            sigma_altitude: f64::NAN,
            roll_pitch_rad: [roll.at(t).unwrap_or(0.0), pitch.at(t).unwrap_or(0.0)],
            dead_reckoning: [f64::NAN; 2],
        });
    }
    Ok(MosaicInputs {
        poses,
        camera,
        calibration: if hfov.is_none() {
            super::CameraPrior::Calibrated
        } else {
            super::CameraPrior::FieldOfView
        },
        frame,
        left_out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn user_inputs_name_the_file_line_and_column_of_bad_values() {
        let dir = std::env::temp_dir().join(format!("inspecsub-mosaic-inputs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cam = write(
            &dir,
            "camera.toml",
            "width = 768\nheight = 576\nfx = 665\nfy = 665\ncx = 383.5\ncy = 287.5\n",
        );
        let imgs = write(&dir, "images.csv", "time,file\n1.0,a.png\n50.0,b.png\n");
        std::fs::write(dir.join("a.png"), b"").unwrap();
        let nav = write(
            &dir,
            "nav.csv",
            "time,latitude,longitude,depth,yaw\n0,41.0,0.5,20,0\n",
        );
        let e = user_inputs(&imgs, &nav, CameraSource::File(&cam))
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("nav.csv") && e.contains("missing required column `altitude`"),
            "{e}"
        );
        let nav = write(
            &dir,
            "nav.csv",
            "time,latitude,longitude,depth,altitude,yaw\n0,41.0,0.5,20,1.5,0\n2,41.0,0.50001,20,1.5,abc\n",
        );
        let e = user_inputs(&imgs, &nav, CameraSource::File(&cam))
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("line 3") && e.contains("column 6") && e.contains("`yaw`"),
            "{e}"
        );
        let nav = write(
            &dir,
            "nav.csv",
            "time,latitude,longitude,depth,altitude,yaw\n0,41.0,0.5,20,1.5,0\n2,41.0,0.50001,20,1.5,10\n",
        );
        let inputs = user_inputs(&imgs, &nav, CameraSource::File(&cam)).unwrap();
        assert_eq!(inputs.poses.len(), 1);
        assert!((inputs.poses[0].yaw_rad - 5f64.to_radians()).abs() < 1e-9);
        assert!(inputs.poses[0].east > 0.0);
        assert_eq!(inputs.left_out.len(), 1);
        assert!(
            inputs.left_out[0].contains("b.png") && inputs.left_out[0].contains("outside"),
            "{:?}",
            inputs.left_out
        );
        // OpenCV's tangential and k3 terms are taken.
        let cam2 = write(
            &dir,
            "camera2.toml",
            "width = 768\nheight = 576\nfx = 665\nfy = 665\ncx = 383.5\ncy = 287.5\np1 = 0.001\nk3 = -0.01\n",
        );
        let c = user_inputs(&imgs, &nav, CameraSource::File(&cam2))
            .unwrap()
            .camera;
        assert_eq!((c.p1, c.p2, c.k3), (0.001, 0.0, -0.01));
        // A bad value: the file, its line and the key.
        let cam3 = write(
            &dir,
            "camera3.toml",
            "width = 768\nheight = 576\nfx = 665\nfy = -665\ncx = 383.5\ncy = 287.5\n",
        );
        let e = user_inputs(&imgs, &nav, CameraSource::File(&cam3))
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("camera3.toml") && e.contains("line 4") && e.contains("`fy`"),
            "{e}"
        );
        // Without a calibration: the first image's size and the field of view.
        image::GrayImage::new(800, 600).save(dir.join("a.png")).unwrap();
        let c = user_inputs(&imgs, &nav, CameraSource::FieldOfView(90.0))
            .unwrap()
            .camera;
        assert_eq!((c.width, c.height), (800, 600));
        assert!((c.fx - 400.0).abs() < 1e-9 && (c.cx - 399.5).abs() < 1e-12);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// OpenCV's own calibration output, copied as `cv::FileStorage` writes it (the matrices' `data`).
    #[test]
    fn opencv_calibration_output_loads() {
        let dir = std::env::temp_dir().join(format!("inspecsub-mosaic-opencv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = write(
            &dir,
            "camera.toml",
            "image_width = 1360\nimage_height = 1024\n\
             camera_matrix = [1736.5, 0.0, 687.0, 0.0, 1738.0, 507.0, 0.0, 0.0, 1.0]\n\
             distortion_coefficients = [0.09, 0.16, -0.0007, 0.0011, 0.2]\n",
        );
        let (c, _) = read_camera(&p).unwrap();
        assert_eq!(
            (c.width, c.height, c.fx, c.fy, c.cx, c.cy),
            (1360, 1024, 1736.5, 1738.0, 687.0, 507.0)
        );
        assert_eq!(c.distortion(), [0.09, 0.16, -0.0007, 0.0011, 0.2]);
        let p = write(
            &dir,
            "rows.toml",
            "width = 1360\nheight = 1024\n\
             camera_matrix = [[1736.5, 0, 687], [0, 1738, 507], [0, 0, 1]]\n\
             distortion_coefficients = [0.09, 0.16, -0.0007, 0.0011]\n",
        );
        let (c2, _) = read_camera(&p).unwrap();
        assert_eq!((c2.fx, c2.cy, c2.k3), (1736.5, 507.0, 0.0));
        let p = write(
            &dir,
            "rational.toml",
            "width = 1360\nheight = 1024\nfx = 1736.5\nfy = 1738\ncx = 687\ncy = 507\n\
             distortion_coefficients = [0.09, 0.16, 0, 0, 0.2, 0.01, 0, 0]\n",
        );
        let e = read_camera(&p).err().unwrap().to_string();
        assert!(
            e.contains("rational.toml") && e.contains("line 7") && e.contains("distortion_coefficients"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
