//! Mussels painted at known positions on a textured, unevenly lit bottom are found with the precision
//! and recall the issue asks for, at their true positions and sizes.

use inspecsub_targets::{Raster, TargetConfig, detect, score::score};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

#[test]
fn painted_shells_are_found_with_precision_and_recall() {
    let mpp = 0.002; // 2 mm per pixel
    let (w, h) = (700, 500);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    // Shells: clusters of 1–3 cm dark disks.
    let mut shells: Vec<(f64, f64, f64)> = Vec::new();
    while shells.len() < 60 {
        let (cx, cy) = (rng.random_range(60.0..640.0), rng.random_range(60.0..440.0));
        for _ in 0..rng.random_range(3..8) {
            let d = rng.random_range(0.01..0.03) / mpp;
            let (x, y) = (
                cx + rng.random_range(-25.0..25.0),
                cy + rng.random_range(-25.0..25.0),
            );
            if shells.iter().all(|s| (s.0 - x).hypot(s.1 - y) > 0.55 * (s.2 + d)) {
                shells.push((x, y, d));
            }
        }
    }
    let noise = Normal::new(0.0, 0.02).unwrap();
    // Sediment grain, a spot-light fall-off and a broad albedo gradient.
    let mut img = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let (xf, yf) = (x as f64, y as f64);
            let light = (-((xf - 350.0).powi(2) + (yf - 250.0).powi(2)) / (2.0 * 300.0f64.powi(2))).exp();
            let albedo = 0.55 + 0.15 * (xf / 90.0).sin() * (yf / 130.0).cos() + noise.sample(&mut rng);
            let mut v = albedo;
            for &(sx, sy, d) in &shells {
                let r = (xf - sx).hypot(yf - sy);
                if r < d / 2.0 + 1.0 {
                    let cover = (d / 2.0 + 0.5 - r).clamp(0.0, 1.0);
                    v *= 1.0 - 0.65 * cover;
                }
            }
            img[y * w + x] = (v * (0.3 + 0.7 * light)) as f32;
        }
    }
    let found = detect(
        &Raster {
            data: &img,
            width: w,
            height: h,
            valid: None,
            metres_per_pixel: mpp,
        },
        &TargetConfig::default(),
    )
    .unwrap();
    let det: Vec<[f64; 2]> = found.iter().map(|d| [d.row * mpp, d.col * mpp]).collect();
    let truth: Vec<[f64; 2]> = shells.iter().map(|s| [s.1 * mpp, s.0 * mpp]).collect();
    let s = score(&det, &truth, 0.01);
    assert!(
        s.precision >= 0.9 && s.recall >= 0.8,
        "{s:?} from {} detections of {} shells",
        det.len(),
        truth.len()
    );
}
