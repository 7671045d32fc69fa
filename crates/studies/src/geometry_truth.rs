//! The "Mosaic geometry" measure on a dive folder:
//!
//! `studies geometry-truth DIVE [--mosaic FILE.tif] [--patch PX] [--step PX]
//! [--search M] [--median-threshold R] [--median-epsilon PX] [--median-passes N] [--json FILE]`
//!
//! Reads `DIVE/mosaic.tif` (or `--mosaic`), the truth orthophoto `DIVE/truth/orthophoto_utm.tif` (both GeoTIFFs in the
//! same UTM zone) and `DIVE/nav.csv` (`std_x`, `std_y`: the navigation's σ north/east over the span of the
//! mosaic's images, from `DIVE/mosaic.json`), runs [`mosaic::truth_check::truth_check`] and prints the
//! residual displacement RMS after the best similarity (mosaic pixels) of the patches that pass the
//! normalised median test, the same over all the measured patches (raw) and the rejected count, and the
//! absolute offset against the navigation's σ, with the wall and process CPU time of the measurement.

use anyhow::Context;
use mosaic::truth_check::{TruthCheckConfig, read_geotiff, truth_check};
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::common::{cpu_seconds as cpu_s, csv_columns};

/// RMS of the navigation's (std_x, std_y) over the rows of nav.csv within [t0, t1].
fn nav_sigma(path: &Path, span: Option<(f64, f64)>) -> anyhow::Result<[f64; 2]> {
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
    for [t, x, y] in csv_columns::read_columns(path, ["time", "std_x", "std_y"])? {
        if let Some((t0, t1)) = span
            && (t < t0 || t > t1)
        {
            continue;
        }
        sx += x.powi(2);
        sy += y.powi(2);
        n += 1;
    }
    if n == 0 {
        anyhow::bail!("{}: no row within the images' time span", path.display());
    }
    Ok([(sx / n as f64).sqrt(), (sy / n as f64).sqrt()])
}

fn image_span(mosaic_json: &Path) -> Option<(f64, f64)> {
    let text = std::fs::read_to_string(mosaic_json).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let times: Vec<f64> = v
        .get("images")?
        .as_array()?
        .iter()
        .filter_map(|i| i.get("time")?.as_f64())
        .collect();
    let t0 = times.iter().copied().fold(f64::INFINITY, f64::min);
    let t1 = times.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (t0 <= t1).then_some((t0, t1))
}

/// The options of `studies geometry-truth`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The dive folder.
    dive: PathBuf,
    /// The mosaic to measure (default `DIVE/mosaic.tif`).
    #[arg(long, value_name = "FILE.tif")]
    mosaic: Option<PathBuf>,
    /// Side of a full-resolution patch, mosaic pixels.
    #[arg(long, value_name = "PX")]
    patch: Option<usize>,
    /// Spacing of the patch grid, mosaic pixels.
    #[arg(long, value_name = "PX")]
    step: Option<usize>,
    /// Largest absolute offset searched, m.
    #[arg(long, value_name = "M")]
    search: Option<f64>,
    /// The normalised median test's threshold.
    #[arg(long, value_name = "R")]
    median_threshold: Option<f64>,
    /// The normalised median test's ε, mosaic pixels.
    #[arg(long, value_name = "PX")]
    median_epsilon: Option<f64>,
    /// Passes of the normalised median test.
    #[arg(long, value_name = "N")]
    median_passes: Option<usize>,
    /// Also write the measurement as JSON here.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

/// Measures the dive's mosaic against its truth orthophoto and prints the figures.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut cfg = TruthCheckConfig::default();
    cfg.patch_px = args.patch.unwrap_or(cfg.patch_px);
    cfg.step_px = args.step.unwrap_or(cfg.step_px);
    cfg.search_m = args.search.unwrap_or(cfg.search_m);
    cfg.median_threshold = args.median_threshold.unwrap_or(cfg.median_threshold);
    cfg.median_epsilon_px = args.median_epsilon.unwrap_or(cfg.median_epsilon_px);
    cfg.median_passes = args.median_passes.unwrap_or(cfg.median_passes);
    let (dive, mosaic_tif, json_out) = (args.dive, args.mosaic, args.json);
    let (w0, c0) = (Instant::now(), cpu_s());
    let mosaic_tif = mosaic_tif.unwrap_or_else(|| dive.join("mosaic.tif"));
    let m = read_geotiff(&mosaic_tif)?;
    let t = read_geotiff(&dive.join("truth").join("orthophoto_utm.tif"))?;
    let (w1, c1) = (Instant::now(), cpu_s());
    let r = truth_check(&m, &t, &cfg)?;
    let (w2, c2) = (Instant::now(), cpu_s());
    let sigma = nav_sigma(
        &dive.join("nav.csv"),
        image_span(&mosaic_tif.with_extension("json")),
    );
    println!(
        "mosaic {}×{} px at {:.2} mm/px; truth {}×{} px at {:.2} mm/px",
        m.width,
        m.height,
        m.pixel_size_m * 1e3,
        t.width,
        t.height,
        t.pixel_size_m * 1e3
    );
    println!(
        "patches: {} used of {} covered ({} px, step {} px); normalised median test: {} rejected, {} untested \
         (threshold {}, ε {} px)",
        r.patches_used,
        r.patches_tried,
        cfg.patch_px,
        cfg.step_px,
        r.patches_rejected,
        r.patches_untested,
        cfg.median_threshold,
        cfg.median_epsilon_px
    );
    if r.patches_used * 5 < r.patches_tried {
        println!(
            "WARNING: fewer than a fifth of the covered patches matched the truth: the mosaic may be too far \
             from the truth (scale or rotation errors over ~10% are not searched) or its texture is shading, \
             not albedo"
        );
    }
    println!(
        "residual after the best similarity, {} validated patches: RMS {:.2} px ({:.2} mm), median {:.2} px, \
         p95 {:.2} px, max {:.2} px",
        r.patches_used - r.patches_rejected,
        r.residual_rms_px,
        r.residual_rms_px * r.mosaic_pixel_m * 1e3,
        r.residual_median_px,
        r.residual_p95_px,
        r.residual_max_px
    );
    println!(
        "  all {} measured patches (raw, same similarity): RMS {:.2} px, p95 {:.2} px, max {:.2} px",
        r.patches_used, r.residual_rms_raw_px, r.residual_p95_raw_px, r.residual_max_raw_px
    );
    println!(
        "similarity: scale error {:+.4}, rotation {:+.3}°",
        r.scale_error, r.rotation_deg
    );
    let [on, oe] = r.offset_north_east_m;
    print!(
        "absolute offset (mosaic − truth): north {on:+.4} m, east {oe:+.4} m (|{:.4}| m)",
        on.hypot(oe)
    );
    match sigma {
        Ok([sn, se]) => println!(
            "; navigation σ north {sn:.4} m, east {se:.4} m → {:.2}σ / {:.2}σ: {}",
            on.abs() / sn,
            oe.abs() / se,
            if on.abs() <= 2.0 * sn && oe.abs() <= 2.0 * se {
                "within 2σ"
            } else {
                "OUTSIDE 2σ"
            }
        ),
        Err(e) => println!("; navigation σ unknown ({e})"),
    }
    println!(
        "time: read {:.2} s wall / {:.2} s CPU, measure {:.2} s wall / {:.2} s CPU",
        (w1 - w0).as_secs_f64(),
        c1 - c0,
        (w2 - w1).as_secs_f64(),
        c2 - c1
    );
    if let Some(p) = json_out {
        let text = serde_json::to_string_pretty(&r)?;
        std::fs::write(&p, text).with_context(|| p.display().to_string())?;
    }
    Ok(())
}
