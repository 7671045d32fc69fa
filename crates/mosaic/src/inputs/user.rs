//! The user-data inputs: `images.csv` (`time,file`), a geodetic `nav.csv` and `camera.toml`
//! (`docs/mosaic-inputs.md`).

use super::series::Series;
use super::{InputError, MosaicInputs};
use crate::PoseInput;
use dive_io::folder::CsvTable;
use std::path::Path;
use types::{CameraModel, Geodetic};

/// `camera.toml` of a user's own vehicle.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct UserCamera {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    #[serde(default)]
    k1: f64,
    #[serde(default)]
    k2: f64,
    #[serde(default)]
    p1: f64,
    #[serde(default)]
    p2: f64,
    #[serde(default)]
    k3: f64,
    #[serde(default)]
    mount_yaw_deg: f64,
}

/// The camera of `camera_toml`, and its mounting yaw on the vehicle, radians.
fn read_camera(camera_toml: &Path) -> Result<(CameraModel, f64), InputError> {
    let bad = |reason: String| InputError::Format {
        file: camera_toml.to_path_buf(),
        reason,
    };
    let text = std::fs::read_to_string(camera_toml).map_err(|source| InputError::Read {
        file: camera_toml.to_path_buf(),
        source,
    })?;
    let uc: UserCamera = toml::from_str(&text).map_err(|e| bad(e.to_string()))?;
    for (name, v) in [("p1", uc.p1), ("p2", uc.p2), ("k3", uc.k3)] {
        if v != 0.0 {
            return Err(bad(format!(
                "`{name}` = {v}: only the radial k1, k2 distortion is modelled; undistort the images first or set {name} = 0"
            )));
        }
    }
    for (name, v) in [("fx", uc.fx), ("fy", uc.fy)] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(format!(
                "`{name}` must be a positive number of pixels, got {v}"
            )));
        }
    }
    if uc.width == 0 || uc.height == 0 {
        return Err(bad("width and height must be positive".into()));
    }
    let camera = CameraModel {
        width: uc.width,
        height: uc.height,
        fx: uc.fx,
        fy: uc.fy,
        cx: uc.cx,
        cy: uc.cy,
        k1: uc.k1,
        k2: uc.k2,
        offset_m: [0.0; 3],
    };
    Ok((camera, uc.mount_yaw_deg.to_radians()))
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
    camera_toml: &Path,
) -> Result<MosaicInputs, InputError> {
    let (camera, mount_yaw) = read_camera(camera_toml)?;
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
        let e = user_inputs(&imgs, &nav, &cam).err().unwrap().to_string();
        assert!(
            e.contains("nav.csv") && e.contains("missing required column `altitude`"),
            "{e}"
        );
        let nav = write(
            &dir,
            "nav.csv",
            "time,latitude,longitude,depth,altitude,yaw\n0,41.0,0.5,20,1.5,0\n2,41.0,0.50001,20,1.5,abc\n",
        );
        let e = user_inputs(&imgs, &nav, &cam).err().unwrap().to_string();
        assert!(
            e.contains("line 3") && e.contains("column 6") && e.contains("`yaw`"),
            "{e}"
        );
        let nav = write(
            &dir,
            "nav.csv",
            "time,latitude,longitude,depth,altitude,yaw\n0,41.0,0.5,20,1.5,0\n2,41.0,0.50001,20,1.5,10\n",
        );
        let inputs = user_inputs(&imgs, &nav, &cam).unwrap();
        assert_eq!(inputs.poses.len(), 1);
        assert!((inputs.poses[0].yaw_rad - 5f64.to_radians()).abs() < 1e-9);
        assert!(inputs.poses[0].east > 0.0);
        assert_eq!(inputs.left_out.len(), 1);
        assert!(
            inputs.left_out[0].contains("b.png") && inputs.left_out[0].contains("outside"),
            "{:?}",
            inputs.left_out
        );
        let cam2 = write(
            &dir,
            "camera2.toml",
            "width = 768\nheight = 576\nfx = 665\nfy = 665\ncx = 383.5\ncy = 287.5\np1 = 0.001\n",
        );
        let e = user_inputs(&imgs, &nav, &cam2).err().unwrap().to_string();
        assert!(e.contains("camera2.toml") && e.contains("p1"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
