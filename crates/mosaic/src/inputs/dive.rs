//! The dive-folder inputs: `nav.csv` from the navigator, the log's altitude and image events,
//! `camera.toml` as a [`CameraModel`].

use super::series::{Series, dead_reckoning};
use super::{InputError, MosaicInputs};
use crate::PoseInput;
use dive_io::{DiveFolder, folder::CsvTable};
use std::path::Path;

/// The columns of `nav.csv` the mosaic reads, after `time`, in the order of the series built from them.
const NAV_COLUMNS: [&str; 8] = ["x", "y", "yaw", "std_x", "std_y", "std_yaw", "z", "std_z"];

/// The poses of a dive folder's images: the smoothed navigation interpolated at each image event of the
/// log's downward camera, the altimeter's range below the camera, the dead reckoning when `nav.csv`
/// has the body velocity.
pub fn dive_inputs(dive: &Path) -> Result<MosaicInputs, InputError> {
    let folder = DiveFolder::new(dive);
    let camera = folder.camera()?;
    let reader = dive_io::DiveReader::open(dive).map_err(|e| InputError::Log {
        file: dive.to_path_buf(),
        reason: format!("opening the dive log: {e}"),
    })?;
    let log_error = |e: &dyn std::fmt::Display| InputError::Log {
        file: reader.log_path().to_path_buf(),
        reason: format!("reading the dive log: {e}"),
    };
    let frame = geo::LocalFrame::new(reader.info().origin);
    let mut altitude = Vec::new();
    let mut events = Vec::new();
    let mut logged_files = std::collections::BTreeSet::new();
    for msg in reader
        .messages_on(&["altitude", "image"])
        .map_err(|e| log_error(&e))?
    {
        let msg = msg.map_err(|e| log_error(&e))?;
        if let types::Message::Image(e) = &msg {
            logged_files.insert(dive.join(&e.file));
        }
        match msg {
            types::Message::Altitude(a) => altitude.push((a.time, a.altitude_m, a.variance_m2)),
            types::Message::Image(e) if e.camera == "down" || e.camera.is_empty() => events.push(e),
            _ => {}
        }
    }
    if altitude.is_empty() {
        return Err(InputError::Log {
            file: reader.log_path().to_path_buf(),
            reason: "the dive log has no altitude messages: the mosaic needs the altimeter for scale".into(),
        });
    }
    let nav = CsvTable::read(&folder.nav_csv())?;
    let time_col = nav.require("time")?;
    let cols: Vec<usize> = NAV_COLUMNS
        .iter()
        .map(|c| nav.require(c))
        .collect::<Result<_, _>>()?;
    // The body velocity, when nav.csv has it, for the dead reckoning.
    let vel_cols = nav.column("u").zip(nav.column("v"));
    let mut series: Vec<Vec<(f64, f64)>> = vec![Vec::new(); NAV_COLUMNS.len()];
    let mut velocity = Vec::new();
    for rec in nav.records() {
        let t = rec.number_at(time_col, "time")?;
        for (k, name) in NAV_COLUMNS.iter().enumerate() {
            let mut v = rec.number_at(cols[k], name)?;
            if *name == "yaw" || *name == "std_yaw" {
                v = v.to_radians();
            }
            series[k].push((t, v));
        }
        if let Some((cu, cv)) = vel_cols {
            velocity.push((t, [rec.number_at(cu, "u")?, rec.number_at(cv, "v")?]));
        }
    }
    let [x, y, yaw, sx, sy, syaw, z, sz]: [Series; 8] =
        std::array::from_fn(|k| Series::new(std::mem::take(&mut series[k]), NAV_COLUMNS[k] == "yaw"));
    let [dr_north, dr_east] = dead_reckoning(velocity, &yaw);
    let alt = Series::new(altitude.iter().map(|a| (a.0, a.1)).collect(), false);
    let alt_var = Series::new(altitude.iter().map(|a| (a.0, a.2)).collect(), false);
    let mut poses = Vec::new();
    let mut left_out = Vec::new();
    for e in events {
        let file = dive.join(&e.file);
        let (Some(n), Some(ea), Some(ps), Some(a)) =
            (x.at(e.time), y.at(e.time), yaw.at(e.time), alt.at(e.time))
        else {
            left_out.push(format!(
                "{}: taken at t = {:.3} s, outside the span of nav.csv or of the altitude",
                file.display(),
                e.time
            ));
            continue;
        };
        poses.push(PoseInput {
            file,
            time: e.time,
            north: n,
            east: ea,
            yaw_rad: types::wrap_angle(ps),
            // The echosounder measures from the vehicle's origin; the camera sits offset_m[2] below it.
            altitude_m: a - camera.offset_m[2],
            // The echosounder's own σ (a variance of 0 or less is no σ at all).
            sigma_altitude: alt_var
                .at(e.time)
                .filter(|v| *v > 0.0)
                .map_or(f64::NAN, f64::sqrt),
            sigma_north: sx.at(e.time).unwrap_or(0.5),
            sigma_east: sy.at(e.time).unwrap_or(0.5),
            sigma_yaw: syaw.at(e.time).unwrap_or(0.03),
            depth_m: z.at(e.time).unwrap_or(f64::NAN),
            sigma_depth: sz.at(e.time).unwrap_or(f64::NAN),
            roll_pitch_rad: [0.0; 2],
            dead_reckoning: [
                dr_north.at(e.time).unwrap_or(f64::NAN),
                dr_east.at(e.time).unwrap_or(f64::NAN),
            ],
        });
    }
    if let Some(recovery) = reader.recovery() {
        left_out.extend(lost_with_the_log(&folder, &logged_files, recovery));
    }
    Ok(MosaicInputs {
        poses,
        camera,
        calibration: super::CameraPrior::Calibrated,
        frame,
        left_out,
    })
}

/// What a damaged log cost the mosaic, said so that nothing vanishes silently: the damage itself (the
/// navigation and altitudes it held are gone too), then every image in the folder whose event was lost
/// with it.
fn lost_with_the_log(
    folder: &DiveFolder,
    logged: &std::collections::BTreeSet<std::path::PathBuf>,
    recovery: &dive_io::RecoveryReport,
) -> Vec<String> {
    let mut out = vec![format!("{recovery}")];
    let images = std::fs::read_dir(folder.images_dir())
        .into_iter()
        .flatten()
        .flatten()
        .map(|entry| entry.path())
        .filter(|p| p.is_file());
    let mut orphans: Vec<_> = images.filter(|p| !logged.contains(p)).collect();
    orphans.sort();
    out.extend(orphans.iter().map(|p| {
        format!(
            "{}: its image event is not in the damaged log {}",
            p.display(),
            recovery.log.display()
        )
    }));
    out
}
