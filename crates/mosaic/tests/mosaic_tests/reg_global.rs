//! Global alignment (eq. 13) over a synthetic lawnmower with a noisy navigation: placements recovered to a
//! few millimetres in {W}, loop closures found, the mosaic anchored where the navigation says on average.

use inspecsub_mosaic as mosaic;

use crate::reg_common;

use mosaic::features::SurfConfig;
use mosaic::register::{PairKind, PoseInput, RegisterConfig, register};
use nalgebra::Matrix3;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use reg_common::*;

struct Dive {
    poses: Vec<PoseInput>,
    truth: Vec<Matrix3<f64>>,
    nav: Vec<Matrix3<f64>>,
}

/// Three north–south legs of 10 images, 0.25 m apart along track and 0.55 m across (≈ 45% side overlap),
/// altitude 1 m; the third leg crosses back over the first leg's start (a loop). The navigation is the truth
/// plus N(0, 3 cm) per axis, N(0, 1°) in yaw and ±1% in altitude.
fn lawnmower(dir: &std::path::Path) -> Dive {
    let cam = camera();
    let bed = Seabed::new(1400, 1700, 42, -1.0, -1.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
    let (sp, sy, sa) = (
        Normal::new(0.0, 0.03).unwrap(),
        Normal::new(0.0, 1f64.to_radians()).unwrap(),
        Normal::new(0.0, 0.01).unwrap(),
    );
    let mut poses = Vec::new();
    let (mut truth, mut nav) = (Vec::new(), Vec::new());
    let mut k = 0;
    for leg in 0..3 {
        for s in 0..10 {
            let along = if leg % 2 == 0 {
                0.25 * s as f64
            } else {
                0.25 * (9 - s) as f64
            };
            let (north, east) = (along, 0.55 * leg as f64);
            let yaw = if leg % 2 == 0 { 0.0 } else { std::f64::consts::PI } + 0.03 * ((k as f64) * 0.7).sin();
            let alt = 1.0 + 0.03 * ((k as f64) * 0.4).cos();
            let tilt = [0.015 * ((k as f64) * 1.3).sin(), 0.015 * ((k as f64) * 0.9).cos()];
            let w = true_world_from_normalised(north, east, yaw, alt, tilt);
            let img = render(&bed, &cam, &w, Water::default(), 1000 + k);
            let file = dir.join(format!("img{k:03}.png"));
            save_png(&img, &file);
            let pose = PoseInput {
                file,
                time: k as f64,
                north: north + sp.sample(&mut rng),
                east: east + sp.sample(&mut rng),
                yaw_rad: yaw + sy.sample(&mut rng),
                altitude_m: alt * (1.0 + sa.sample(&mut rng)),
                sigma_north: 0.03,
                sigma_east: 0.03,
                sigma_yaw: 1f64.to_radians(),
                depth_m: f64::NAN,
                sigma_depth: f64::NAN,
                sigma_altitude: f64::NAN,
                roll_pitch_rad: [0.0; 2],
                dead_reckoning: [f64::NAN; 2],
            };
            nav.push(mosaic::register::nav_similarity(&pose, &cam));
            truth.push(w);
            poses.push(pose);
            k += 1;
        }
    }
    Dive { poses, truth, nav }
}

/// Per-image 5×5 grid of undistorted pixels mapped by `est` (pixel → {W}) and by the truth: (estimate, truth)
/// pairs of points in {W}, metres.
fn grid_points(est: &[Matrix3<f64>], truth: &[Matrix3<f64>]) -> Vec<([f64; 2], [f64; 2])> {
    let cam = camera();
    let ki = k(&cam).try_inverse().unwrap();
    let mut out = Vec::new();
    for (e, t) in est.iter().zip(truth) {
        for gy in 0..5 {
            for gx in 0..5 {
                let p = [gx as f64 * 319.0 / 4.0, gy as f64 * 239.0 / 4.0];
                out.push((
                    mosaic::homography::apply(e, p),
                    mosaic::homography::apply(&(t * ki), p),
                ));
            }
        }
    }
    out
}

/// RMS distance between estimate and truth, metres.
fn rms_abs(p: &[([f64; 2], [f64; 2])]) -> f64 {
    (p.iter()
        .map(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2))
        .sum::<f64>()
        / p.len() as f64)
        .sqrt()
}

/// Mean offset estimate − truth, metres.
fn mean_offset(p: &[([f64; 2], [f64; 2])]) -> [f64; 2] {
    let n = p.len() as f64;
    [
        p.iter().map(|(a, b)| a[0] - b[0]).sum::<f64>() / n,
        p.iter().map(|(a, b)| a[1] - b[1]).sum::<f64>() / n,
    ]
}

/// RMS after removing the best 2-D similarity (closed-form least squares in complex numbers): the mosaic's
/// internal distortion, what the "after removing the best similarity" measures.
fn rms_after_similarity(p: &[([f64; 2], [f64; 2])]) -> f64 {
    let n = p.len() as f64;
    let ce = [
        p.iter().map(|(a, _)| a[0]).sum::<f64>() / n,
        p.iter().map(|(a, _)| a[1]).sum::<f64>() / n,
    ];
    let ct = [
        p.iter().map(|(_, b)| b[0]).sum::<f64>() / n,
        p.iter().map(|(_, b)| b[1]).sum::<f64>() / n,
    ];
    // a = Σ conj(e) t / Σ |e|² with e, t centred, as complex numbers x + iy.
    let (mut re, mut im, mut den) = (0.0, 0.0, 0.0);
    for (a, b) in p {
        let (ex, ey, tx, ty) = (a[0] - ce[0], a[1] - ce[1], b[0] - ct[0], b[1] - ct[1]);
        re += ex * tx + ey * ty;
        im += ex * ty - ey * tx;
        den += ex * ex + ey * ey;
    }
    let (ar, ai) = (re / den, im / den);
    let s2: f64 = p
        .iter()
        .map(|(a, b)| {
            let (ex, ey) = (a[0] - ce[0], a[1] - ce[1]);
            let (mx, my) = (ar * ex - ai * ey + ct[0], ai * ex + ar * ey + ct[1]);
            (mx - b[0]).powi(2) + (my - b[1]).powi(2)
        })
        .sum();
    (s2 / n).sqrt()
}

#[test]
fn lawnmower_is_recovered_to_millimetres_with_loop_closures() {
    let dir = temp_dir("reg-global");
    let dive = lawnmower(&dir);
    let cam = camera();
    let cfg = RegisterConfig {
        surf: SurfConfig {
            initial_step: 1,
            ..SurfConfig::default()
        },
        cache_dir: Some(dir.join("mosaic-cache")),
        // Keep the dev-profile test short: the strongest cross-leg overlaps are enough to close the loops.
        min_overlap: 0.35,
        ..RegisterConfig::default()
    };
    let t0 = std::time::Instant::now();
    let stages = std::sync::Mutex::new(Vec::<(String, f64)>::new());
    let reg = register(&dive.poses, &cam, &cfg, &|p| {
        let mut s = stages.lock().unwrap();
        let name = format!("{:?}", p.stage);
        if s.last().is_none_or(|(n, _)| *n != name) {
            s.push((name, t0.elapsed().as_secs_f64()));
        }
    })
    .unwrap();
    let secs = t0.elapsed().as_secs_f64();
    eprintln!("stage start times: {:?}", stages.lock().unwrap());
    let est: Vec<Matrix3<f64>> = reg.placements.iter().map(|p| p.image_to_world).collect();
    let ki = k(&cam).try_inverse().unwrap();
    let nav_px: Vec<Matrix3<f64>> = dive.nav.iter().map(|s| s * ki).collect();
    let (p_est, p_nav) = (grid_points(&est, &dive.truth), grid_points(&nav_px, &dive.truth));
    let (rel_est, rel_nav) = (rms_after_similarity(&p_est), rms_after_similarity(&p_nav));
    let off_est = mean_offset(&p_est);
    let loops = reg.pairs.iter().filter(|p| p.kind == PairKind::Loop).count();
    let cons = reg
        .pairs
        .iter()
        .filter(|p| p.kind == PairKind::Consecutive)
        .count();
    eprintln!(
        "{secs:.1} s; pairs: {cons} consecutive, {loops} loop, {} tried, {} rounds; align rms {:.3} px max {:.3} px prior rms {:.2}",
        reg.stats.pairs_tried,
        reg.stats.loop_iterations,
        reg.stats.rms_px,
        reg.stats.max_px,
        reg.stats.prior_rms
    );
    eprintln!(
        "vs truth: aligned abs {:.2} mm, after best similarity {:.2} mm, offset ({:.2}, {:.2}) mm; \
         nav alone abs {:.2} mm, after best similarity {:.2} mm",
        rms_abs(&p_est) * 1e3,
        rel_est * 1e3,
        off_est[0] * 1e3,
        off_est[1] * 1e3,
        rms_abs(&p_nav) * 1e3,
        rel_nav * 1e3
    );
    assert!(reg.skipped.is_empty());
    assert_eq!(cons, 29, "every consecutive pair registers");
    assert!(loops >= 10, "cross-leg loop pairs found: {loops}");
    assert!(reg.stats.unconstrained.is_empty());
    // The mosaic's internal geometry: a few mm (ground sampling ≈ 3.6 mm/px), where the navigation is off by cm.
    assert!(rel_est < 0.004, "relative rms {:.2} mm", rel_est * 1e3);
    assert!(
        rel_nav > 0.02,
        "the navigation alone is off by {:.1} mm",
        rel_nav * 1e3
    );
    // The mean offset is within 3σ of the mean of 30 independent 3 cm fixes (16 mm).
    let bound = 3.0 * 0.03 / (30f64).sqrt();
    assert!(
        off_est[0].abs() < bound && off_est[1].abs() < bound,
        "offset {off_est:?} beyond {bound}"
    );
    // mosaic.json serialises.
    let json = serde_json::to_string(&reg).unwrap();
    assert!(json.contains("\"kind\":\"loop\""));
    // The cache was written, one file per image.
    assert_eq!(std::fs::read_dir(dir.join("mosaic-cache")).unwrap().count(), 30);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_missing_image_is_skipped_and_named() {
    let dir = temp_dir("reg-missing");
    let cam = camera();
    let bed = Seabed::new(700, 700, 5, -0.7, -0.7);
    let mut poses = Vec::new();
    for k in 0..3 {
        let north = 0.25 * k as f64;
        let w = true_world_from_normalised(north, 0.0, 0.0, 1.0, [0.0, 0.0]);
        let file = dir.join(format!("i{k}.png"));
        if k != 1 {
            save_png(&render(&bed, &cam, &w, Water::default(), k), &file);
        }
        poses.push(PoseInput {
            file,
            time: k as f64,
            north,
            east: 0.0,
            yaw_rad: 0.0,
            altitude_m: 1.0,
            sigma_north: 0.02,
            sigma_east: 0.02,
            sigma_yaw: 0.01,
            depth_m: f64::NAN,
            sigma_depth: f64::NAN,
            sigma_altitude: f64::NAN,
            roll_pitch_rad: [0.0; 2],
            dead_reckoning: [f64::NAN; 2],
        });
    }
    let cfg = RegisterConfig {
        surf: SurfConfig {
            initial_step: 1,
            ..SurfConfig::default()
        },
        ..RegisterConfig::default()
    };
    let reg = register(&poses, &cam, &cfg, &|_| {}).unwrap();
    assert_eq!(reg.placements.len(), 2);
    assert_eq!(reg.skipped.len(), 1);
    assert!(reg.skipped[0].file.ends_with("i1.png"), "{:?}", reg.skipped);
    // 0 and 2 overlap by 50%: found as a non-consecutive pair of the remaining images 0 and 1.
    assert_eq!(reg.pairs.len(), 1);
    let mut bad = poses.clone();
    bad[0].altitude_m = f64::NAN;
    let err = register(&bad, &cam, &cfg, &|_| {}).unwrap_err().to_string();
    assert!(err.contains("i0.png") && err.contains("altitude"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
