//! The mussel detector measured on a flown dive, separately on the simulator's truth orthophoto (the
//! bottom's albedo at 1 mm/px: the detector alone, no lights, water or mosaic geometry) and on the dive's
//! mosaic (the whole chain). A measuring aid, not a criterion: it prints precision and recall and writes
//! every detection's features, labelled true or false, for study.
//!
//! `TARGETS_DIVE=/path/to/dive cargo test --release -p inspecsub-targets --test targets_tests targets_dive:: -- --ignored
//! --nocapture` (the dive needs `mosaic.json`, `mosaic.tif` and `truth/`). Optional: `TARGETS_CONTRAST`
//! (min_contrast), `TARGETS_OUT` (folder for `*_det.csv` and crops, default the system's temp folder),
//! `TARGETS_AT="col,row[,half];…"` (crops of the mosaic with detections in red, truth in green).

use inspecsub_targets::dive_files::{read_mosaic, read_truth_targets};
use inspecsub_targets::mosaic_count::mosaic_parts;
use inspecsub_targets::score::{EvaluationConfig, evaluate, match_pairs};
use inspecsub_targets::{Detection, Raster, TargetConfig, detect, erode_mask};
use std::path::{Path, PathBuf};

fn dive() -> PathBuf {
    PathBuf::from(std::env::var("TARGETS_DIVE").expect("set TARGETS_DIVE to a dive folder"))
}

fn out_dir() -> PathBuf {
    std::env::var("TARGETS_OUT").map_or_else(|_| std::env::temp_dir(), PathBuf::from)
}

fn config() -> TargetConfig {
    let mut cfg = TargetConfig::default();
    if let Ok(v) = std::env::var("TARGETS_CONTRAST") {
        cfg.min_contrast = v.parse().expect("TARGETS_CONTRAST: a number");
    }
    cfg
}

fn truth(dive: &Path) -> Vec<[f64; 3]> {
    read_truth_targets(dive)
        .unwrap()
        .expect("the dive has truth/targets.csv")
}

/// Process CPU time (user + system, all threads), s.
fn cpu_s() -> f64 {
    let mut ru = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage fills the struct it is given.
    let ru = unsafe {
        libc::getrusage(libc::RUSAGE_SELF, ru.as_mut_ptr());
        ru.assume_init()
    };
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(ru.ru_utime) + t(ru.ru_stime)
}

/// Writes each detection's features and whether it matched a true shell (after `offset`).
fn write_features(name: &str, found: &[Detection], pts: &[[f64; 2]], truth: &[[f64; 2]], offset: [f64; 2]) {
    let aligned: Vec<[f64; 2]> = pts.iter().map(|p| [p[0] + offset[0], p[1] + offset[1]]).collect();
    let pairs = match_pairs(&aligned, truth, 0.015);
    let mut matched = vec![false; found.len()];
    for p in &pairs {
        matched[p.0] = true;
    }
    let mut csv = String::from("col,row,len_mm,wid_mm,contrast,snr,sharp,matched,near_mm\n");
    for ((d, m), p) in found.iter().zip(&matched).zip(&aligned) {
        let near = truth
            .iter()
            .map(|t| (t[0] - p[0]).hypot(t[1] - p[1]))
            .fold(f64::INFINITY, f64::min);
        csv.push_str(&format!(
            "{:.0},{:.0},{:.1},{:.1},{:.3},{:.2},{:.2},{},{:.0}\n",
            d.col,
            d.row,
            d.diameter_m * 1e3,
            d.width_m * 1e3,
            d.contrast,
            d.snr,
            d.sharpness,
            *m as u8,
            near * 1e3
        ));
    }
    let path = out_dir().join(format!("{name}_det.csv"));
    std::fs::write(&path, csv).unwrap();
    eprintln!("features: {}", path.display());
}

#[test]
#[ignore = "needs a flown dive (TARGETS_DIVE); see the module doc"]
fn on_the_truth_orthophoto() {
    let dive = dive();
    #[derive(serde::Deserialize)]
    struct Info {
        width: usize,
        height: usize,
        origin_easting_m: f64,
        origin_northing_m: f64,
        pixel_size_m: f64,
    }
    let folder = dive_io::DiveFolder::new(&dive);
    let info: Info = dive_io::folder::read_json(&folder.truth_orthophoto_utm_json()).unwrap();
    let data = mosaic::truth_check::read_geotiff(&folder.truth_orthophoto_utm_tif())
        .unwrap()
        .gray;
    assert_eq!(data.len(), info.width * info.height);
    // UTM → {W} through the mosaic's grid, which is in the same UTM zone (pixel corners both).
    let m = read_mosaic(&dive).unwrap();
    let g = &m.report.grid;
    let to_world = |col: f64, row: f64| {
        let e = info.origin_easting_m + (col + 0.5) * info.pixel_size_m;
        let n = info.origin_northing_m - (row + 0.5) * info.pixel_size_m;
        let mc = (e - g.origin_easting_m) / g.pixel_size_m - 0.5;
        let mr = (g.origin_northing_m - n) / g.pixel_size_m - 0.5;
        let (wn, we) = g.grid.world(mc, mr);
        [wn, we]
    };
    let cfg = config();
    let (t0, c0) = (std::time::Instant::now(), cpu_s());
    let found = detect(
        &Raster {
            data: &data,
            width: info.width,
            height: info.height,
            valid: None,
            metres_per_pixel: info.pixel_size_m,
        },
        &cfg,
    )
    .unwrap();
    eprintln!(
        "truth ortho {} × {} px: detect {:.1} s wall, {:.1} s CPU, {} found",
        info.width,
        info.height,
        t0.elapsed().as_secs_f64(),
        cpu_s() - c0,
        found.len()
    );
    let pts: Vec<[f64; 2]> = found.iter().map(|d| to_world(d.col, d.row)).collect();
    let truth: Vec<[f64; 2]> = truth(&dive).iter().map(|t| [t[0], t[1]]).collect();
    // truth/targets.csv lists the shells inside truth/orthophoto.json's view, a north-up {W} rectangle
    // a little smaller than the UTM raster: count only there, inside by the longest shell.
    #[derive(serde::Deserialize)]
    struct View {
        width: f64,
        height: f64,
        metres_per_pixel: f64,
        north_m: f64,
        east_m: f64,
    }
    let v: View =
        dive_io::folder::read_json(&dive_io::DiveFolder::new(&dive).truth_orthophoto_json()).unwrap();
    let margin = cfg.max_diameter_m;
    let covered = |p: [f64; 2]| {
        p[0] <= v.north_m - margin
            && p[0] >= v.north_m - v.height * v.metres_per_pixel + margin
            && p[1] >= v.east_m + margin
            && p[1] <= v.east_m + v.width * v.metres_per_pixel - margin
    };
    let strength: Vec<f64> = found.iter().map(|d| d.strength()).collect();
    let ecfg = EvaluationConfig {
        search_radius_m: 0.05,
        ..Default::default()
    };
    let ev = evaluate(&pts, &strength, &truth, &ecfg, covered, |_| 0);
    eprintln!(
        "truth ortho: precision {:.3}, recall {:.3} ({} TP, {} FP, {} FN; {} shells in the raster; offset {:?} m)",
        ev.score.precision,
        ev.score.recall,
        ev.score.true_positives,
        ev.score.false_positives,
        ev.score.false_negatives,
        ev.truth_in_coverage,
        ev.offset_m
    );
    write_features("ortho", &found, &pts, &truth, ev.offset_m);
}

#[test]
#[ignore = "needs a flown dive (TARGETS_DIVE); see the module doc"]
fn on_the_mosaic() {
    let dive = dive();
    let m = read_mosaic(&dive).unwrap();
    let g = m.report.grid.grid.clone();
    let mpp = m.report.grid.pixel_size_m;
    let cfg = config();
    let (t0, c0) = (std::time::Instant::now(), cpu_s());
    let found = detect(
        &Raster {
            data: &m.gray,
            width: g.width,
            height: g.height,
            valid: Some(&m.valid),
            metres_per_pixel: mpp,
        },
        &cfg,
    )
    .unwrap();
    eprintln!(
        "mosaic {} × {} px: detect {:.1} s wall, {:.1} s CPU, {} found",
        g.width,
        g.height,
        t0.elapsed().as_secs_f64(),
        cpu_s() - c0,
        found.len()
    );
    let pts: Vec<[f64; 2]> = found
        .iter()
        .map(|d| {
            let (n, e) = g.world(d.col, d.row);
            [n, e]
        })
        .collect();
    let raw = truth(&dive);
    let truth: Vec<[f64; 2]> = raw.iter().map(|t| [t[0], t[1]]).collect();
    let a = g.pixel_to_world;
    let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
    let to_px = |p: [f64; 2]| {
        let (n, e) = (p[0] - a[0][2], p[1] - a[1][2]);
        (
            (a[1][1] * n - a[0][1] * e) / det,
            (-a[1][0] * n + a[0][0] * e) / det,
        )
    };
    let margin = (cfg.max_diameter_m / mpp).ceil() as usize;
    let eroded = erode_mask(&m.valid, g.width, g.height, margin);
    let covered = |p: [f64; 2]| {
        let (c, r) = to_px(p);
        let (c, r) = (c.round(), r.round());
        c >= 0.0
            && r >= 0.0
            && (c as usize) < g.width
            && (r as usize) < g.height
            && eroded[r as usize * g.width + c as usize]
    };
    let strength: Vec<f64> = found.iter().map(|d| d.strength()).collect();
    let parts = mosaic_parts(&dive, &m.report);
    let ev = evaluate(
        &pts,
        &strength,
        &truth,
        &EvaluationConfig::default(),
        covered,
        |p| parts.at(p),
    );
    eprintln!(
        "mosaic: precision {:.3}, recall {:.3} ({} TP, {} FP, {} FN; {} shells in coverage, {} detections \
         there; {} parts; local RMS {:?} m)",
        ev.score.precision,
        ev.score.recall,
        ev.score.true_positives,
        ev.score.false_positives,
        ev.score.false_negatives,
        ev.truth_in_coverage,
        ev.detected_in_coverage,
        ev.components.len(),
        ev.matched_rms_m
    );
    // How many false detections lie far (> 5 cm) from any true shell, after the offset: bare bottom.
    let o = ev.offset_m;
    let far = pts
        .iter()
        .filter(|p| covered(**p))
        .filter(|p| {
            truth
                .iter()
                .all(|t| (t[0] - p[0] - o[0]).hypot(t[1] - p[1] - o[1]) > 0.05)
        })
        .count();
    eprintln!("mosaic: {far} detections in coverage more than 5 cm from any true shell");
    write_features("mosaic", &found, &pts, &truth, o);
    let mut tcsv = String::from("col,row,len_mm\n");
    for t in &raw {
        let p = [t[0] - o[0], t[1] - o[1]];
        if covered(p) {
            let (c, r) = to_px(p);
            tcsv.push_str(&format!("{c:.0},{r:.0},{:.1}\n", t[2] * 1e3));
        }
    }
    std::fs::write(out_dir().join("mosaic_truth.csv"), tcsv).unwrap();
    for (ci, at) in std::env::var("TARGETS_AT")
        .unwrap_or_default()
        .split(';')
        .filter(|s| !s.is_empty())
        .enumerate()
    {
        let v: Vec<i64> = at.split(',').map(|s| s.trim().parse().unwrap()).collect();
        let (c0, r0, half) = (v[0], v[1], v.get(2).copied().unwrap_or(150));
        let side = (2 * half) as u32;
        let mut img = image::RgbImage::new(side, side);
        for y in 0..side as i64 {
            for x in 0..side as i64 {
                let (c, r) = (c0 - half + x, r0 - half + y);
                let v = if c >= 0 && r >= 0 && (c as usize) < g.width && (r as usize) < g.height {
                    m.gray[r as usize * g.width + c as usize] as u8
                } else {
                    0
                };
                img.put_pixel(x as u32, y as u32, image::Rgb([v, v, v]));
            }
        }
        let mut put = |c: f64, r: f64, col: [u8; 3]| {
            let (x, y) = (
                (c - (c0 - half) as f64).round() as i64,
                (r - (r0 - half) as f64).round() as i64,
            );
            if x >= 0 && y >= 0 && x < side as i64 && y < side as i64 {
                img.put_pixel(x as u32, y as u32, image::Rgb(col));
            }
        };
        for t in &raw {
            let (c, r) = to_px([t[0] - o[0], t[1] - o[1]]);
            for k in -3..=3 {
                put(c + k as f64, r, [0, 255, 0]);
                put(c, r + k as f64, [0, 255, 0]);
            }
        }
        for d in &found {
            let (a, b) = (d.diameter_m / 2.0 / mpp, d.width_m / 2.0 / mpp);
            for k in 0..64 {
                let t = k as f64 / 64.0 * std::f64::consts::TAU;
                let (u, v) = (a * t.cos(), b * t.sin());
                let (s, c) = d.axis_rad.sin_cos();
                put(d.col + u * c - v * s, d.row + u * s + v * c, [255, 0, 0]);
            }
        }
        img.save(out_dir().join(format!("mosaic_crop{ci}.png"))).unwrap();
    }
}
