//! Manual inspection aid: `T7_DIVE=/path cargo test -p inspecsub-report --test dive_debug -- --ignored --nocapture`.

use inspecsub_report::dive::{mosaic_parts, read_mosaic, read_truth_targets};
use inspecsub_report::targets::{EvaluationConfig, Raster, TargetConfig, detect, erode_mask, evaluate};

#[test]
#[ignore]
fn dump() {
    let dive = std::path::PathBuf::from(std::env::var("T7_DIVE").unwrap());
    let m = read_mosaic(&dive).unwrap();
    let g = m.report.grid.grid.clone();
    let mpp = m.report.grid.pixel_size_m;
    let mut cfg = TargetConfig::default();
    if let Ok(v) = std::env::var("T7_SNR") {
        cfg.min_snr = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("T7_CON") {
        cfg.min_contrast = v.parse().unwrap();
    }
    let t0 = std::time::Instant::now();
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
        "detect {:.1} s, {} found",
        t0.elapsed().as_secs_f64(),
        found.len()
    );
    let pts: Vec<[f64; 2]> = found
        .iter()
        .map(|d| {
            let (n, e) = g.world(d.col, d.row);
            [n, e]
        })
        .collect();
    let truth: Vec<[f64; 2]> = read_truth_targets(&dive)
        .unwrap()
        .unwrap()
        .iter()
        .map(|t| [t[0], t[1]])
        .collect();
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
    let sr: f64 = std::env::var("T7_SR").map(|v| v.parse().unwrap()).unwrap_or(1.0);
    let ecfg = EvaluationConfig {
        match_radius_m: 0.015,
        search_radius_m: sr,
        ..Default::default()
    };
    let parts = mosaic_parts(&dive, &m.report);
    let ev = evaluate(&pts, &strength, &truth, &ecfg, covered, |p| parts.at(p));
    eprintln!("{ev:?}");
    let o = ev.offset_m;
    let pc_apply = |p: [f64; 2]| [p[0] + o[0], p[1] + o[1]];
    let pc_unapply = |p: [f64; 2]| [p[0] - o[0], p[1] - o[1]];
    // Per-detection features with match label, for threshold study (whole-mosaic offset).
    let aligned: Vec<[f64; 2]> = pts.iter().map(|p| pc_apply(*p)).collect();
    let mut csv = String::from("col,row,len_mm,wid_mm,contrast,snr,matched,covered,sharp\n");
    for (d, p) in found.iter().zip(&aligned) {
        let near = truth
            .iter()
            .map(|t| (t[0] - p[0]).hypot(t[1] - p[1]))
            .fold(f64::INFINITY, f64::min);
        let cov = covered(pc_unapply(*p));
        csv.push_str(&format!(
            "{:.0},{:.0},{:.1},{:.1},{:.3},{:.1},{},{},{:.2}\n",
            d.col,
            d.row,
            d.diameter_m * 1e3,
            d.width_m * 1e3,
            d.contrast,
            d.snr,
            (near <= 0.015) as u8,
            cov as u8,
            d.sharpness
        ));
    }
    std::fs::write("/tmp/t7_det.csv", csv).unwrap();
    let mut tcsv = String::from("col,row,len_mm,found\n");
    let raw = read_truth_targets(&dive).unwrap().unwrap();
    for t in &raw {
        let p = pc_unapply([t[0], t[1]]);
        if !covered(p) {
            continue;
        }
        let (c, r) = to_px(p);
        let f = aligned.iter().any(|q| (q[0] - t[0]).hypot(q[1] - t[1]) <= 0.015);
        tcsv.push_str(&format!("{:.0},{:.0},{:.1},{}\n", c, r, t[2] * 1e3, f as u8));
    }
    std::fs::write("/tmp/t7_truth.csv", tcsv).unwrap();
    // Crop overlay around a pixel given by T7_AT=col,row.
    for (ci, at) in std::env::var("T7_AT")
        .unwrap_or_default()
        .split(';')
        .filter(|s| !s.is_empty())
        .enumerate()
    {
        let v: Vec<i64> = at.split(',').map(|s| s.parse().unwrap()).collect();
        let (c0, r0, half) = (v[0], v[1], v.get(2).copied().unwrap_or(300));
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
            let (c, r) = to_px(pc_unapply([t[0], t[1]]));
            for k in -4..=4 {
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
        img.save(format!("/tmp/t7_crop{ci}.png")).unwrap();
    }
}
