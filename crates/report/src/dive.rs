//! Gathering a dive folder into the report and the mussel count: reads the log, reruns the navigator
//! (filtered and smoothed, so both can be compared with the raw fixes and truth), reads the mosaic's
//! products and the simulator's truth when present.

use crate::html::{ErrorSeries, Preview, ReportData, Table, Track};
use crate::svg::Lane;
use crate::targets::{
    Detection, EvaluationConfig, Raster, Score, TargetConfig, density, detect, erode_mask, evaluate,
};
use mosaic::output::MosaicReport;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use types::{CameraModel, Message};

/// Why a dive could not be reported.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be read or parsed.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The dive log could not be read.
    #[error(transparent)]
    Log(#[from] dive_io::DiveError),
}

fn file_err(path: &Path, reason: impl ToString) -> ReportError {
    ReportError::File {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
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
pub fn read_mosaic(dive: &Path) -> Result<MosaicRaster, ReportError> {
    let json = dive.join("mosaic.json");
    let text = std::fs::read_to_string(&json).map_err(|e| file_err(&json, e))?;
    let report: MosaicReport = serde_json::from_str(&text).map_err(|e| file_err(&json, e))?;
    let tif = if report.geotiff.is_absolute() {
        report.geotiff.clone()
    } else {
        dive.join(&report.geotiff)
    };
    let tif = if tif.exists() {
        tif
    } else {
        dive.join("mosaic.tif")
    };
    // The same reader the geometry check uses (8-bit grey, optionally with alpha, and its georeference).
    let raster = mosaic::truth_check::read_geotiff(&tif).map_err(|e| file_err(&tif, e))?;
    let (w, h, gray, valid) = (raster.width, raster.height, raster.gray, raster.valid);
    if (w, h) != (report.grid.grid.width, report.grid.grid.height) {
        return Err(file_err(&tif, "raster size differs from mosaic.json's grid"));
    }
    Ok(MosaicRaster { gray, valid, report })
}

/// When the dive has the simulator's truth orthophoto (`truth/orthophoto_utm.tif`): the mosaic's geometry
/// against it ([`mosaic::truth_check`]: NCC displacement field, best similarity removed), as a table and
/// in the summary.
fn geometry_against_truth(dive: &Path, geotiff: &Path, d: &mut ReportData) {
    let truth_path = dive.join("truth").join("orthophoto_utm.tif");
    if !truth_path.exists() {
        return;
    }
    let tif = if geotiff.is_absolute() {
        geotiff.to_path_buf()
    } else {
        dive.join(geotiff)
    };
    // A dive folder moved since it was mosaicked: its own mosaic.tif.
    let tif = if tif.exists() {
        tif
    } else {
        dive.join("mosaic.tif")
    };
    let key = "Mosaic geometry vs truth orthophoto (best similarity removed)";
    let checked = mosaic::truth_check::read_geotiff(&tif).and_then(|m| {
        let truth = mosaic::truth_check::read_geotiff(&truth_path)?;
        mosaic::truth_check::truth_check(&m, &truth, &Default::default())
    });
    match checked {
        Ok(c) => {
            let mm = c.mosaic_pixel_m * 1e3;
            d.tables.push(Table {
                title: "Mosaic geometry against the truth orthophoto".into(),
                header: [
                    "patches used",
                    "residual RMS",
                    "median",
                    "p95",
                    "scale error",
                    "rotation",
                    "offset (N, E)",
                ]
                .map(String::from)
                .to_vec(),
                rows: vec![vec![
                    format!(
                        "{} of {} ({} rejected by the median test)",
                        c.patches_used, c.patches_tried, c.patches_rejected
                    ),
                    format!(
                        "{:.1} px ({:.1} mm); raw {:.1} px",
                        c.residual_rms_px,
                        c.residual_rms_px * mm,
                        c.residual_rms_raw_px
                    ),
                    format!("{:.1} px", c.residual_median_px),
                    format!("{:.1} px", c.residual_p95_px),
                    format!("{:+.2}%", 100.0 * c.scale_error),
                    format!("{:+.2}°", c.rotation_deg),
                    format!(
                        "{:+.3} m, {:+.3} m",
                        c.offset_north_east_m[0], c.offset_north_east_m[1]
                    ),
                ]],
            });
            d.summary.push((
                key.into(),
                format!(
                    "{:.1} px RMS ({:.1} mm; raw {:.1} px, {} of {} patches rejected), offset {:.3} m",
                    c.residual_rms_px,
                    c.residual_rms_px * mm,
                    c.residual_rms_raw_px,
                    c.patches_rejected,
                    c.patches_used,
                    c.offset_north_east_m[0].hypot(c.offset_north_east_m[1])
                ),
            ));
        }
        Err(e) => d.summary.push((key.into(), format!("not measured: {e}"))),
    }
}

/// What `inspecsub targets` found.
#[derive(Debug, Clone)]
pub struct TargetsOutcome {
    /// Detections with their {W} position (north, east), m.
    pub found: Vec<(Detection, [f64; 2])>,
    /// Against `truth/targets.csv`, when the dive has it (match radius: the largest shell radius).
    pub score: Option<Score>,
    /// True shells inside the mosaic's coverage.
    pub truth_in_coverage: usize,
    /// RMS distance of matched detections from their true shells after removing the common offset, m:
    /// the mosaic's local geometric error.
    pub matched_rms_m: Option<f64>,
    /// The common (north, east) offset of the detections from truth, m: the mosaic's georeference error.
    pub matched_bias_m: Option<[f64; 2]>,
    /// Density cell, m.
    pub cell_m: f64,
}

/// The configuration the report reruns the navigator with: the one the dive was smoothed with
/// (`nav-smooth.toml`, written by `inspecsub demo`), else the online navigator's (`nav.toml`), else the
/// defaults.
pub fn navigation_config(dive: &Path) -> Result<nav::NavConfig, ReportError> {
    for name in ["nav-smooth.toml", "nav.toml"] {
        let path = dive.join(name);
        if path.exists() {
            let text = std::fs::read_to_string(&path).map_err(|e| file_err(&path, e))?;
            return nav::NavConfig::from_toml_str(&text).map_err(|e| file_err(&path, e));
        }
    }
    Ok(nav::NavConfig::default())
}
/// Reads `truth/targets.csv` (`x,y,z,diameter_m`, {W}).
pub fn read_truth_targets(dive: &Path) -> Result<Option<Vec<[f64; 3]>>, ReportError> {
    let path = dive.join("truth").join("targets.csv");
    if !path.exists() {
        return Ok(None);
    }
    let mut rdr = csv::Reader::from_path(&path).map_err(|e| file_err(&path, e))?;
    let headers = rdr.headers().map_err(|e| file_err(&path, e))?.clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| file_err(&path, format!("no `{name}` column")))
    };
    let (cx, cy, cd) = (col("x")?, col("y")?, col("diameter_m")?);
    let mut out = Vec::new();
    for (line, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| file_err(&path, e))?;
        let num = |c: usize| -> Result<f64, ReportError> {
            rec.get(c)
                .and_then(|s| s.trim().parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    file_err(
                        &path,
                        format!("line {}: column {} is not a number", line + 2, c + 1),
                    )
                })
        };
        out.push([num(cx)?, num(cy)?, num(cd)?]);
    }
    Ok(Some(out))
}

/// The mosaic's grey levels back in the blend's linear intensity (`mosaic.json` `blend.tone_range`: the
/// intensities that map to 0 and 255), scaled so that the range's top stays 255. The shell detector's
/// contrasts are relative to the background's brightness, so they must not depend on the stretch the
/// 8-bit product got: cropping the mosaic to where its height map holds (dark borders gone) raised the
/// stretch's floor from 45 to 76 and the contrasts with it (on the demo dive, 68 false shells instead of
/// 27). Without a range (another tool's mosaic) the grey levels are taken as linear.
fn linear_intensity(gray: &[f32], (lo, hi): (f64, f64)) -> Vec<f32> {
    if !(lo.is_finite() && hi.is_finite() && hi > lo && lo >= 0.0) {
        return gray.to_vec();
    }
    let (a, b) = ((lo / hi * 255.0) as f32, ((hi - lo) / hi) as f32);
    gray.iter().map(|&g| a + b * g).collect()
}

/// Detects mussels on the dive's mosaic, writes `targets.csv` and `density.csv`, and scores them against
/// truth when the dive has it.
pub fn run_targets(dive: &Path, cfg: &TargetConfig) -> Result<TargetsOutcome, ReportError> {
    let m = read_mosaic(dive)?;
    let grid = &m.report.grid.grid;
    let linear = linear_intensity(&m.gray, m.report.blend.tone_range);
    let raster = Raster {
        data: &linear,
        width: grid.width,
        height: grid.height,
        valid: Some(&m.valid),
        metres_per_pixel: m.report.grid.pixel_size_m,
    };
    let tif = dive.join("mosaic.tif");
    let found: Vec<(Detection, [f64; 2])> = detect(&raster, cfg)
        .map_err(|e| file_err(&tif, e))?
        .into_iter()
        .map(|d| {
            let (n, e) = grid.world(d.col, d.row);
            (d, [n, e])
        })
        .collect();
    let out = dive.join("targets.csv");
    let mut text = String::from("x,y,diameter_m,contrast,width_m,heading_deg,snr\n");
    for (d, p) in &found {
        // The long axis mapped through the grid's linear part: heading clockwise from north in {W}.
        let a = &grid.pixel_to_world;
        let (c, s) = (d.axis_rad.cos(), d.axis_rad.sin());
        let (dn, de) = (a[0][0] * c + a[0][1] * s, a[1][0] * c + a[1][1] * s);
        let heading = de.atan2(dn).to_degrees().rem_euclid(180.0);
        text.push_str(&format!(
            "{:.4},{:.4},{:.4},{:.3},{:.4},{:.1},{:.1}\n",
            p[0], p[1], d.diameter_m, d.contrast, d.width_m, heading, d.snr
        ));
    }
    std::fs::write(&out, text).map_err(|e| file_err(&out, e))?;
    let cell_m = 0.5;
    let pts: Vec<[f64; 2]> = found.iter().map(|f| f.1).collect();
    let dmap = density(&pts, cell_m);
    let dpath = dive.join("density.csv");
    let mut text = String::from("x,y,mussels_per_m2\n");
    for r in 0..dmap.rows {
        for c in 0..dmap.cols {
            let (n, e) = (
                dmap.north0 + (r as f64 + 0.5) * cell_m,
                dmap.east0 + (c as f64 + 0.5) * cell_m,
            );
            text.push_str(&format!("{n:.3},{e:.3},{}\n", dmap.per_m2[r * dmap.cols + c]));
        }
    }
    std::fs::write(&dpath, text).map_err(|e| file_err(&dpath, e))?;

    let (mut sc, mut inside, mut rms, mut bias) = (None, 0, None, None);
    if let Some(truth) = read_truth_targets(dive)? {
        // Only shells the mosaic covers can be counted: the whole shell and the ring the detector compares
        // it with must be covered, so the coverage is eroded by the longest shell.
        let inv = invert_affine(&grid.pixel_to_world);
        let margin = (cfg.max_diameter_m / m.report.grid.pixel_size_m).ceil() as usize;
        let eroded = erode_mask(&m.valid, grid.width, grid.height, margin);
        let covered = |p: [f64; 2]| {
            let Some(inv) = inv else { return false };
            let c = (inv[0][0] * p[0] + inv[0][1] * p[1] + inv[0][2]).round();
            let r = (inv[1][0] * p[0] + inv[1][1] * p[1] + inv[1][2]).round();
            c >= 0.0
                && r >= 0.0
                && (c as usize) < grid.width
                && (r as usize) < grid.height
                && eroded[r as usize * grid.width + c as usize]
        };
        let truth_pts: Vec<[f64; 2]> = truth.iter().map(|t| [t[0], t[1]]).collect();
        let strength: Vec<f64> = found.iter().map(|f| f.0.strength()).collect();
        let ecfg = EvaluationConfig {
            match_radius_m: cfg.max_diameter_m / 2.0,
            search_radius_m: offset_search_radius(dive),
            ..EvaluationConfig::default()
        };
        // Remove the mosaic's absolute offset (acoustic navigation: decimetres) before matching shells.
        let parts = mosaic_parts(dive, &m.report);
        let ev = evaluate(&pts, &strength, &truth_pts, &ecfg, covered, |p| parts.at(p));
        inside = ev.truth_in_coverage;
        rms = ev.matched_rms_m;
        bias = Some([-ev.offset_m[0], -ev.offset_m[1]]);
        sc = Some(ev.score);
    }
    Ok(TargetsOutcome {
        found,
        score: sc,
        truth_in_coverage: inside,
        matched_rms_m: rms,
        matched_bias_m: bias,
        cell_m,
    })
}

/// The connected parts of the mosaic (images linked by registration), located by the blended images'
/// centres on the ground; one part when `mosaic.json` has no registration or `camera.toml` is missing.
pub fn mosaic_parts(dive: &Path, report: &MosaicReport) -> crate::targets::ComponentMap {
    #[derive(serde::Deserialize)]
    struct Principal {
        cx: f64,
        cy: f64,
    }
    let principal = std::fs::read_to_string(dive.join("camera.toml"))
        .ok()
        .and_then(|t| toml::from_str::<Principal>(&t).ok());
    let (Some(reg), Some(pp)) = (&report.registration, principal) else {
        return crate::targets::ComponentMap::new(Vec::new(), Vec::new());
    };
    let part = reg.linked_parts();
    let blended: std::collections::HashSet<&Path> = report.images.iter().map(|i| i.file.as_path()).collect();
    let (mut centres, mut parts) = (Vec::new(), Vec::new());
    for (p, &k) in reg.placements.iter().zip(&part) {
        if !blended.contains(p.file.as_path()) {
            continue;
        }
        let h = &p.image_to_world;
        let row = |r: usize| h[(r, 0)] * pp.cx + h[(r, 1)] * pp.cy + h[(r, 2)];
        let z = row(2);
        if z.abs() > 1e-12 {
            centres.push([row(0) / z, row(1) / z]);
            parts.push(k);
        }
    }
    crate::targets::ComponentMap::new(centres, parts)
}

/// How far the mosaic's georeference may be off: 3σ of the navigation's horizontal uncertainty, the
/// largest over the dive (`nav.csv`'s `std_x`, `std_y`), within 5 cm – 3 m; 1 m without `nav.csv`.
pub(crate) fn offset_search_radius(dive: &Path) -> f64 {
    let Ok(mut rdr) = csv::Reader::from_path(dive.join("nav.csv")) else {
        return 1.0;
    };
    let Ok(headers) = rdr.headers().cloned() else {
        return 1.0;
    };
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
    worst.map_or(1.0, |s| (3.0 * s).clamp(0.05, 3.0))
}

fn invert_affine(a: &[[f64; 3]; 2]) -> Option<[[f64; 3]; 2]> {
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    if det.abs() < 1e-18 {
        return None;
    }
    let (i00, i01, i10, i11) = (a[1][1] / det, -a[0][1] / det, -a[1][0] / det, a[0][0] / det);
    Some([
        [i00, i01, -(i00 * a[0][2] + i01 * a[1][2])],
        [i10, i11, -(i10 * a[0][2] + i11 * a[1][2])],
    ])
}

fn fmt_opt(v: Option<f64>, unit: &str, scale: f64, digits: usize) -> String {
    v.map(|x| format!("{:.*} {unit}", digits, x * scale))
        .unwrap_or_else(|| "–".into())
}

/// Gathers everything the report shows from the dive folder.
pub fn gather(dive: &Path) -> Result<ReportData, ReportError> {
    // Arrival order for the navigator (a USBL fix arrives seconds after the ping time it carries), time
    // order for everything else.
    let reader = dive_io::DiveReader::open(dive)?;
    let (info, recovery) = (reader.info().clone(), reader.recovery().cloned());
    let arrival: Vec<Message> = reader.messages_in_file_order()?.collect::<Result<_, _>>()?;
    let mut messages = arrival.clone();
    messages.sort_by(|a, b| a.time().total_cmp(&b.time()));
    let mut d = ReportData {
        title: format!("INSPECSUB dive report — {}", dive.display()),
        ..Default::default()
    };
    d.summary.push(("Dive".into(), info.description.clone()));
    d.summary.push((
        "Origin of {W}".into(),
        format!(
            "{:.6}° N, {:.6}° E",
            info.origin.latitude_deg, info.origin.longitude_deg
        ),
    ));
    if let Some(r) = &recovery {
        d.summary.push(("Log damage".into(), format!("{r:?}")));
    }
    let stats = dive_io::LogStats::from_messages(messages.iter());
    if let Some((t0, t1)) = stats.time_range() {
        d.summary.push(("Duration".into(), format!("{:.1} s", t1 - t0)));
    }
    let mut rates = Table {
        title: "Sensor channels".into(),
        header: [
            "channel",
            "messages",
            "rate (Hz)",
            "gaps > 3 periods",
            "time backwards",
        ]
        .map(String::from)
        .to_vec(),
        rows: vec![],
    };
    for c in &stats.channels {
        rates.rows.push(vec![
            c.channel.clone(),
            c.count.to_string(),
            c.mean_rate_hz
                .map(|r| format!("{r:.2}"))
                .unwrap_or_else(|| "–".into()),
            c.gaps.len().to_string(),
            c.backwards.len().to_string(),
        ]);
    }
    d.tables.push(rates);

    // Mission timeline: per behaviour, the intervals it was active; events and aborts as marks.
    let mut open: BTreeMap<String, f64> = BTreeMap::new();
    let mut lanes: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    let mut mode_lanes: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    let mut last_mode: Option<(String, f64)> = None;
    let mut t_last = 0.0;
    for m in &messages {
        if let Message::Mission(s) = m {
            t_last = s.time;
            for a in &s.active {
                let name = a.split('#').next().unwrap_or(a).to_string();
                open.entry(name).or_insert(s.time);
            }
            let active: Vec<String> = s
                .active
                .iter()
                .map(|a| a.split('#').next().unwrap_or(a).to_string())
                .collect();
            let closing: Vec<String> = open.keys().filter(|k| !active.contains(k)).cloned().collect();
            for k in closing {
                let start = open.remove(&k).unwrap_or(s.time);
                lanes.entry(k).or_default().push((start, s.time));
            }
            match &last_mode {
                Some((mode, _)) if *mode == s.mode => {}
                _ => {
                    if let Some((mode, since)) = last_mode.take() {
                        mode_lanes
                            .entry(format!("mode: {mode}"))
                            .or_default()
                            .push((since, s.time));
                    }
                    last_mode = Some((s.mode.clone(), s.time));
                }
            }
            for e in &s.events {
                if e.contains("alarm") || e.contains("abort") || e.contains("leak") || e.contains("fail") {
                    d.marks.push((s.time, e.clone()));
                }
            }
        }
    }
    for (k, start) in open {
        lanes.entry(k).or_default().push((start, t_last));
    }
    if let Some((mode, since)) = last_mode {
        mode_lanes
            .entry(format!("mode: {mode}"))
            .or_default()
            .push((since, t_last));
    }
    let palette = [
        "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22",
    ];
    for (i, (name, intervals)) in mode_lanes.into_iter().chain(lanes).enumerate() {
        d.lanes.push(Lane {
            name,
            intervals,
            color: palette[i % palette.len()].into(),
        });
    }
    d.marks.truncate(40);

    // Navigation: raw fixes, filtered, smoothed, truth.
    let fixes: Vec<types::VehicleFix> = messages
        .iter()
        .filter_map(|m| {
            if let Message::VehicleFix(f) = m {
                Some(f.clone())
            } else {
                None
            }
        })
        .collect();
    let truth_poses: Vec<types::TruthPose> = messages
        .iter()
        .filter_map(|m| {
            if let Message::TruthPose(p) = m {
                Some(p.clone())
            } else {
                None
            }
        })
        .collect();
    let nav_cfg = navigation_config(dive)?;
    let (t0, t1) = stats.time_range().unwrap_or((0.0, 0.0));
    let times: Vec<f64> = (0..)
        .map(|k| t0 + k as f64 * 0.5)
        .take_while(|t| *t <= t1)
        .collect();
    let run = nav::run(arrival, &times, &nav_cfg, true);
    let truth = nav::evaluate::Truth::new(truth_poses.clone());
    d.tracks.push(Track {
        name: "USBL fixes".into(),
        color: "#999".into(),
        points: fixes.iter().map(|f| [f.time, f.x, f.y]).collect(),
        dots: true,
    });
    let track = |name: &str, color: &str, est: &[nav::NavEstimate]| Track {
        name: name.into(),
        color: color.into(),
        points: est
            .iter()
            .map(|e| [e.time, e.state.mean[0], e.state.mean[1]])
            .collect(),
        dots: false,
    };
    d.tracks.push(track("filtered", "#1f77b4", &run.filtered));
    if let Some(s) = &run.smoothed {
        d.tracks.push(track("smoothed", "#2ca02c", s));
    }
    if !truth.is_empty() {
        d.tracks.push(Track {
            name: "truth".into(),
            color: "#000".into(),
            points: truth_poses
                .iter()
                .step_by(5)
                .map(|p| [p.time, p.x, p.y])
                .collect(),
            dots: false,
        });
        let errs = |name: &str, color: &str, est: &[nav::NavEstimate]| {
            let mut e = ErrorSeries {
                name: name.into(),
                color: color.into(),
                ..Default::default()
            };
            for x in est {
                if let Some((p, _)) = truth.at(x.time) {
                    e.north.push([x.time, x.state.mean[0] - p[0], 3.0 * x.std(0)]);
                    e.east.push([x.time, x.state.mean[1] - p[1], 3.0 * x.std(1)]);
                }
            }
            e
        };
        d.errors.push(errs("filtered", "#1f77b4", &run.filtered));
        if let Some(s) = &run.smoothed {
            d.errors.push(errs("smoothed", "#2ca02c", s));
        }
        let mut acc = Table {
            title: "Navigation against truth (horizontal)".into(),
            header: [
                "trajectory",
                "samples",
                "RMSE",
                "average NEES (χ² 95 % band)",
                "truth inside 3σ",
            ]
            .map(String::from)
            .to_vec(),
            rows: vec![],
        };
        let mut row = |name: &str, e: Option<nav::Evaluation>| {
            if let Some(e) = e {
                acc.rows.push(vec![
                    name.into(),
                    e.samples.to_string(),
                    format!("{:.3} m", e.rmse_horizontal_m),
                    format!("{:.2} ({:.2}–{:.2})", e.anees, e.anees_band.0, e.anees_band.1),
                    format!("{:.1} %", 100.0 * e.inside_3sigma),
                ]);
                d.summary.push((
                    format!("Horizontal RMSE, {name}"),
                    format!("{:.3} m", e.rmse_horizontal_m),
                ));
            }
        };
        row("raw USBL fixes", nav::evaluate_fixes(&fixes, &truth));
        row("filtered", nav::evaluate_estimates(&run.filtered, &truth));
        if let Some(s) = &run.smoothed {
            row("smoothed", nav::evaluate_estimates(s, &truth));
        }
        d.tables.push(acc);
    }
    let mut used = Table {
        title: "Navigator: measurements used and rejected".into(),
        header: [
            "sensor",
            "received",
            "fused",
            "fused late",
            "gated (outliers)",
            "non-finite",
            "time backwards",
        ]
        .map(String::from)
        .to_vec(),
        rows: vec![],
    };
    for (s, st) in nav::Sensor::ALL.iter().zip(&run.report.sensors) {
        used.rows.push(vec![
            format!("{s:?}"),
            st.received.to_string(),
            st.fused.to_string(),
            st.fused_late.to_string(),
            st.gated.to_string(),
            st.non_finite.to_string(),
            st.time_backwards.to_string(),
        ]);
    }
    d.tables.push(used);

    // Mosaic products.
    let json = dive.join("mosaic.json");
    if json.exists() {
        let text = std::fs::read_to_string(&json).map_err(|e| file_err(&json, e))?;
        let rep: MosaicReport = serde_json::from_str(&text).map_err(|e| file_err(&json, e))?;
        let cam_path = dive.join("camera.toml");
        let camera: Option<CameraModel> = std::fs::read_to_string(&cam_path)
            .ok()
            .and_then(|t| toml::from_str(&t).ok());
        let (w, h) = camera
            .as_ref()
            .map(|c| (c.width as f64, c.height as f64))
            .unwrap_or((768.0, 576.0));
        let apply = |hm: &[f64; 9], u: f64, v: f64| {
            let z = hm[6] * u + hm[7] * v + hm[8];
            [
                (hm[3] * u + hm[4] * v + hm[5]) / z,
                (hm[0] * u + hm[1] * v + hm[2]) / z,
            ]
        };
        let centres: Vec<[f64; 2]> = rep
            .images
            .iter()
            .map(|im| apply(&im.image_to_world, w / 2.0, h / 2.0))
            .collect();
        d.footprints = rep
            .images
            .iter()
            .map(|im| {
                [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
                    .iter()
                    .map(|&(u, v)| apply(&im.image_to_world, u, v))
                    .collect()
            })
            .collect();
        if let Some(reg) = &rep.registration {
            d.pairs = reg
                .pairs
                .iter()
                .filter(|p| p.i < centres.len() && p.j < centres.len())
                .map(|p| {
                    (
                        centres[p.i],
                        centres[p.j],
                        !matches!(p.kind, mosaic::PairKind::Consecutive),
                    )
                })
                .collect();
            let loops = d.pairs.iter().filter(|p| p.2).count();
            d.tables.push(Table {
                title: "Registration".into(),
                header: [
                    "images",
                    "pairs",
                    "loop closures",
                    "loop rounds",
                    "RMS transfer error",
                    "max",
                    "unconstrained images",
                ]
                .map(String::from)
                .to_vec(),
                rows: vec![vec![
                    rep.images.len().to_string(),
                    reg.pairs.len().to_string(),
                    loops.to_string(),
                    reg.stats.loop_iterations.to_string(),
                    format!("{:.2} px", reg.stats.rms_px),
                    format!("{:.2} px", reg.stats.max_px),
                    reg.stats.unconstrained.len().to_string(),
                ]],
            });
            d.summary.push((
                "Mosaic RMS transfer error".into(),
                format!("{:.2} px", reg.stats.rms_px),
            ));
        }
        d.summary.push((
            "Mosaic".into(),
            format!(
                "{} × {} px at {:.1} mm/px, EPSG:{}",
                rep.grid.grid.width,
                rep.grid.grid.height,
                rep.grid.pixel_size_m * 1000.0,
                rep.grid.epsg
            ),
        ));
        geometry_against_truth(dive, &rep.geotiff, &mut d);
        let png_path = dive.join("mosaic.png");
        if let Ok(png) = std::fs::read(&png_path) {
            let width = image::ImageReader::new(std::io::Cursor::new(&png))
                .with_guessed_format()
                .ok()
                .and_then(|r| r.into_dimensions().ok())
                .map(|(w, _)| w)
                .ok_or_else(|| file_err(&png_path, "not a readable PNG"))?;
            let mpp = rep.grid.pixel_size_m * rep.grid.grid.width as f64 / width.max(1) as f64;
            d.preview = Some(Preview {
                png,
                width,
                metres_per_pixel: mpp,
            });
        }
    }

    // Mussels.
    let tpath = dive.join("targets.csv");
    if tpath.exists() {
        let mut rdr = csv::Reader::from_path(&tpath).map_err(|e| file_err(&tpath, e))?;
        for rec in rdr.records() {
            let rec = rec.map_err(|e| file_err(&tpath, e))?;
            let x: f64 = rec
                .get(0)
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| file_err(&tpath, "bad x"))?;
            let y: f64 = rec
                .get(1)
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| file_err(&tpath, "bad y"))?;
            d.targets_found.push([y, x]);
        }
        if let Some(truth) = read_truth_targets(dive)? {
            d.targets_true = truth.iter().map(|t| [t[1], t[0]]).collect();
        }
        if d.preview.is_some()
            && let Ok(o) = run_targets_score_only(dive)
        {
            let mut t = Table {
                title: "Zebra mussels".into(),
                header: [
                    "found",
                    "placed (in coverage)",
                    "precision",
                    "recall",
                    "local position RMS",
                    "mosaic offset (N, E)",
                ]
                .map(String::from)
                .to_vec(),
                rows: vec![],
            };
            let (p, r) = o
                .score
                .map(|s| (format!("{:.3}", s.precision), format!("{:.3}", s.recall)))
                .unwrap_or_default();
            t.rows.push(vec![
                o.found.to_string(),
                o.truth_in_coverage.to_string(),
                p,
                r,
                fmt_opt(o.matched_rms_m, "mm", 1000.0, 1),
                o.matched_bias_m
                    .map(|b| format!("{:.3}, {:.3} m", b[0], b[1]))
                    .unwrap_or_else(|| "–".into()),
            ]);
            // The multiview count (`report::multiview::run_dive`), when the dive has one.
            let mpath = dive.join("targets-multiview-score.json");
            if let Some(m) = std::fs::read_to_string(&mpath)
                .ok()
                .and_then(|t| serde_json::from_str::<crate::multiview::MultiViewScore>(&t).ok())
            {
                let e = m.evaluation.as_ref();
                t.rows.push(vec![
                    format!("{} (in the frames, triangulated)", m.found),
                    e.map(|e| e.truth_in_coverage.to_string()).unwrap_or_default(),
                    e.map(|e| format!("{:.3}", e.score.precision)).unwrap_or_default(),
                    e.map(|e| format!("{:.3}", e.score.recall)).unwrap_or_default(),
                    fmt_opt(e.and_then(|e| e.matched_rms_m), "mm", 1000.0, 1),
                    e.map(|e| format!("{:.3}, {:.3} m", -e.offset_m[0], -e.offset_m[1]))
                        .unwrap_or_else(|| "–".into()),
                ]);
                if let Some(e) = e {
                    d.summary.push((
                        "Mussels in the frames (multiview), precision / recall".into(),
                        format!("{:.3} / {:.3}", e.score.precision, e.score.recall),
                    ));
                }
            }
            d.tables.push(t);
            if let Some(rms) = o.matched_rms_m {
                d.summary.push((
                    "Mosaic local geometric error (matched mussels, RMS)".into(),
                    format!("{:.1} mm", rms * 1e3),
                ));
            }
            if let Some(b) = o.matched_bias_m {
                d.summary.push((
                    "Mosaic georeference offset vs truth".into(),
                    format!("{:.3} m", b[0].hypot(b[1])),
                ));
            }
        }
    }
    Ok(d)
}

/// The figures of `targets-score.json` written by [`write_targets_score`].
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct TargetsScore {
    /// Detections.
    pub found: usize,
    /// True shells in coverage.
    pub truth_in_coverage: usize,
    /// Precision / recall, when truth exists.
    pub score: Option<Score>,
    /// RMS distance of matched detections, m.
    pub matched_rms_m: Option<f64>,
    /// Mean offset of matched detections, m.
    pub matched_bias_m: Option<[f64; 2]>,
}

/// Writes `DIVE/targets-score.json` from an outcome, so the report does not detect again.
pub fn write_targets_score(dive: &Path, o: &TargetsOutcome) -> Result<(), ReportError> {
    let s = TargetsScore {
        found: o.found.len(),
        truth_in_coverage: o.truth_in_coverage,
        score: o.score,
        matched_rms_m: o.matched_rms_m,
        matched_bias_m: o.matched_bias_m,
    };
    let path = dive.join("targets-score.json");
    let text = serde_json::to_string_pretty(&s).map_err(|e| file_err(&path, e))?;
    std::fs::write(&path, text).map_err(|e| file_err(&path, e))
}

fn run_targets_score_only(dive: &Path) -> Result<TargetsScore, ReportError> {
    let path = dive.join("targets-score.json");
    let text = std::fs::read_to_string(&path).map_err(|e| file_err(&path, e))?;
    serde_json::from_str(&text).map_err(|e| file_err(&path, e))
}

/// Writes `DIVE/report.html`; returns its path.
pub fn write_report(dive: &Path) -> Result<PathBuf, ReportError> {
    let data = gather(dive)?;
    let path = dive.join("report.html");
    std::fs::write(&path, crate::html::render(&data)).map_err(|e| file_err(&path, e))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    #[test]
    fn shell_contrast_does_not_depend_on_the_mosaics_stretch() {
        // A shell 30 % darker than its background, linear intensities, tone-mapped as the blend does
        // (`(lin − lo) / (hi − lo) · 255`) with two different floors.
        let (background, shell, hi) = (150.0f64, 105.0f64, 230.0f64);
        for lo in [45.0, 76.0] {
            let dn = |lin: f64| ((lin - lo) / (hi - lo) * 255.0) as f32;
            let back = linear_intensity(&[dn(background), dn(shell)], (lo, hi));
            assert!(
                (1.0 - back[1] as f64 / back[0] as f64 - 0.3).abs() < 1e-4,
                "lo {lo}: {back:?}"
            );
            // The stretched grey levels themselves would say otherwise.
            assert!((1.0 - dn(shell) as f64 / dn(background) as f64 - 0.3).abs() > 0.1);
        }
        // No range (another tool's mosaic): the grey levels as they are.
        assert_eq!(linear_intensity(&[10.0, 20.0], (0.0, 0.0)), vec![10.0, 20.0]);
    }

    use super::*;

    #[test]
    fn the_report_navigates_with_the_smoothing_config_else_the_online_one_else_the_defaults() {
        let dir = std::env::temp_dir().join(format!("inspecsub-nav-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        assert_eq!(navigation_config(&dir).unwrap(), nav::NavConfig::default());
        let with = |a: f64| nav::NavConfig {
            accel_noise_std: [a, a, 0.2, 0.05],
            ..Default::default()
        };
        std::fs::write(dir.join("nav.toml"), toml::to_string(&with(0.2)).unwrap()).unwrap();
        assert_eq!(navigation_config(&dir).unwrap(), with(0.2));
        std::fs::write(dir.join("nav-smooth.toml"), toml::to_string(&with(0.05)).unwrap()).unwrap();
        assert_eq!(navigation_config(&dir).unwrap(), with(0.05));
        // A broken file is an error naming it, not a silent fallback.
        std::fs::write(dir.join("nav-smooth.toml"), "accel_noise_std = 3").unwrap();
        let e = navigation_config(&dir).unwrap_err().to_string();
        assert!(e.contains("nav-smooth.toml"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
