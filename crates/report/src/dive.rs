//! Gathering a dive folder into the report: reads the log, reruns the navigator (filtered and smoothed,
//! so both can be compared with the raw fixes and truth), reads the mosaic's products, the mussel
//! counts' figures ([`targets`]) and the simulator's truth when present. [`gather`] is a sequence of
//! named steps, one per section of the report, each adding its tables and summary lines in the order the
//! report shows them.

use crate::html::{ErrorSeries, Preview, ReportData, Table, Track};
use crate::svg::Lane;
use dive_io::DiveFolder;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use targets::dive_files;
use types::Message;

/// Why a dive could not be reported.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file of the dive could not be read, parsed or written (the error names it).
    #[error(transparent)]
    File(#[from] targets::DiveFileError),
    /// The dive log could not be read.
    #[error(transparent)]
    Log(#[from] dive_io::DiveError),
}

fn file_err(path: &Path, reason: impl ToString) -> ReportError {
    ReportError::File(targets::DiveFileError::file(path, reason))
}

/// When the dive has the simulator's truth orthophoto (`truth/orthophoto_utm.tif`): the mosaic's geometry
/// against it ([`mosaic::truth_check`]: NCC displacement field, best similarity removed), as a table and
/// in the summary. Measured where the mosaic was drawn on measured relief (its quality raster), as the
/// counts are: elsewhere the position is a guess the quality raster already states.
fn geometry_against_truth(dive: &Path, geotiff: &Path, d: &mut ReportData) {
    let truth_path = DiveFolder::new(dive).truth_orthophoto_utm_tif();
    if !truth_path.exists() {
        return;
    }
    let tif = dive_files::mosaic_geotiff(dive, geotiff);
    let key = "Mosaic geometry vs truth orthophoto (best similarity removed)";
    let measured = dive_files::read_mosaic_report(dive)
        .ok()
        .and_then(|r| {
            let size = (r.grid.grid.width, r.grid.grid.height);
            dive_files::on_measured_relief(dive, &r, &tif, size).ok()
        })
        .flatten();
    let checked = mosaic::truth_check::read_geotiff(&tif).and_then(|mut m| {
        if let Some(mask) = measured.filter(|mask| mask.len() == m.valid.len()) {
            for (v, k) in m.valid.iter_mut().zip(mask) {
                *v = *v && k;
            }
        }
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

/// The configuration the report reruns the navigator with: the one the dive was smoothed with
/// (`nav-smooth.toml`, written by `inspecsub demo`), else the online navigator's (`nav.toml`), else the
/// defaults.
pub fn navigation_config(dive: &Path) -> Result<nav::NavConfig, ReportError> {
    let folder = DiveFolder::new(dive);
    for path in [folder.nav_smooth_toml(), folder.nav_toml()] {
        if path.exists() {
            let text = std::fs::read_to_string(&path).map_err(|e| file_err(&path, e))?;
            return nav::NavConfig::from_toml_str(&text).map_err(|e| file_err(&path, e));
        }
    }
    Ok(nav::NavConfig::default())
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
    let stats = log_summary(&info, recovery.as_ref(), &messages, &mut d);
    mission_timeline(&messages, &mut d);
    navigation(dive, arrival, &messages, &stats, &mut d)?;
    mosaic_products(dive, &mut d)?;
    mussels(dive, &mut d)?;
    Ok(d)
}

/// The dive's description, the log's damage and duration, and the sensor channels' rates.
fn log_summary(
    info: &types::DiveInfo,
    recovery: Option<&dive_io::RecoveryReport>,
    messages: &[Message],
    d: &mut ReportData,
) -> dive_io::LogStats {
    d.summary.push(("Dive".into(), info.description.clone()));
    d.summary.push((
        "Origin of {W}".into(),
        format!(
            "{:.6}° N, {:.6}° E",
            info.origin.latitude_deg, info.origin.longitude_deg
        ),
    ));
    if let Some(r) = recovery {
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
    stats
}

/// Mission timeline: per behaviour, the intervals it was active; events and aborts as marks.
fn mission_timeline(messages: &[Message], d: &mut ReportData) {
    let mut open: BTreeMap<String, f64> = BTreeMap::new();
    let mut lanes: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    let mut mode_lanes: BTreeMap<String, Vec<(f64, f64)>> = BTreeMap::new();
    let mut last_mode: Option<(String, f64)> = None;
    let mut t_last = 0.0;
    for m in messages {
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
}

/// Navigation: raw fixes, filtered, smoothed, truth; against truth when the log has it, and the
/// measurements the navigator used and rejected.
fn navigation(
    dive: &Path,
    arrival: Vec<Message>,
    messages: &[Message],
    stats: &dive_io::LogStats,
    d: &mut ReportData,
) -> Result<(), ReportError> {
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
                Some(*p)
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
    Ok(())
}

/// The mosaic's products: footprints, registration, grid, geometry against truth, preview.
fn mosaic_products(dive: &Path, d: &mut ReportData) -> Result<(), ReportError> {
    if DiveFolder::new(dive).mosaic_json().exists() {
        let rep = dive_files::read_mosaic_report(dive)?;
        let camera = dive_files::read_camera(dive).ok();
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
        d.tables.push(crate::mosaic_quality::table(&rep));
        geometry_against_truth(dive, &rep.geotiff, d);
        let png_path = DiveFolder::new(dive).mosaic_png();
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
    Ok(())
}

/// The mussel counts: the mosaic's detections and truth on the map, their figures and the multiview
/// count's (`targets-score.json`, `targets-multiview-score.json`).
fn mussels(dive: &Path, d: &mut ReportData) -> Result<(), ReportError> {
    if let Some(found) = targets::mosaic_count::read_targets_positions(dive)? {
        d.targets_found = found.iter().map(|p| [p[1], p[0]]).collect();
        if let Some(truth) = dive_files::read_truth_targets(dive)? {
            d.targets_true = truth.iter().map(|t| [t[1], t[0]]).collect();
        }
        if d.preview.is_some()
            && let Ok(o) = targets::mosaic_count::read_targets_score(dive)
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
            // The multiview count (`targets::multiview::run_dive`), when the dive has one.
            if let Ok(m) = targets::multiview::read_multiview_score(dive) {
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
    Ok(())
}

/// Writes `DIVE/report.html`; returns its path.
pub fn write_report(dive: &Path) -> Result<PathBuf, ReportError> {
    let data = gather(dive)?;
    let path = DiveFolder::new(dive).report_html();
    dive_io::folder::write_atomic(&path, crate::html::render(&data).as_bytes())
        .map_err(targets::DiveFileError::from)?;
    Ok(path)
}

#[cfg(test)]
mod tests {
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
        let folder = DiveFolder::new(&dir);
        std::fs::write(folder.nav_toml(), toml::to_string(&with(0.2)).unwrap()).unwrap();
        assert_eq!(navigation_config(&dir).unwrap(), with(0.2));
        std::fs::write(folder.nav_smooth_toml(), toml::to_string(&with(0.05)).unwrap()).unwrap();
        assert_eq!(navigation_config(&dir).unwrap(), with(0.05));
        // A broken file is an error naming it, not a silent fallback.
        std::fs::write(folder.nav_smooth_toml(), "accel_noise_std = 3").unwrap();
        let e = navigation_config(&dir).unwrap_err().to_string();
        assert!(e.contains("nav-smooth.toml"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
