//! Registration on a faint bottom (clear water over smooth sediment: the texture is real but weak against
//! the sensor noise), against the truth. Features alone link only some consecutive pairs there; the
//! navigation's relative prediction (its errors are nearly common to images taken close together), the
//! adaptive SURF threshold and the correlation search must link them all, placed to millimetres.

use inspecsub_mosaic as mosaic;

use crate::reg_common;

use mosaic::register::{PairKind, PoseInput, RegisterConfig, register};
use nalgebra::Matrix3;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use reg_common::*;

/// One leg of 10 images 8 cm apart at 1 m altitude over a seabed of a seventh of the usual contrast, with
/// a navigation that is off by a common 6 cm but says σ = 15 cm (like a smoothed USBL/DVL navigation).
fn faint_leg(dir: &std::path::Path) -> (Vec<PoseInput>, Vec<Matrix3<f64>>) {
    let cam = camera();
    let mut bed = Seabed::new(700, 1000, 7, -0.6, -0.7);
    for y in 0..bed.tex.height() {
        for v in bed.tex.row_mut(y) {
            *v = 0.5 + (*v - 0.5) / 7.0;
        }
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let jitter = Normal::new(0.0, 0.002).unwrap();
    let water = Water {
        noise_sigma: 0.012,
        ..Water::default()
    };
    let (mut poses, mut truth) = (Vec::new(), Vec::new());
    for k in 0..10 {
        let (north, east) = (0.08 * k as f64, 0.0);
        let yaw = 0.02 * (k as f64 * 0.9).sin();
        let alt = 1.0 + 0.02 * (k as f64 * 0.5).cos();
        let w = true_world_from_normalised(north, east, yaw, alt, [0.0, 0.0]);
        let file = dir.join(format!("faint{k:02}.png"));
        save_png(&render(&bed, &cam, &w, water, 500 + k), &file);
        poses.push(PoseInput {
            file,
            time: 0.5 * k as f64,
            north: north + 0.05 + jitter.sample(&mut rng),
            east: east - 0.035 + jitter.sample(&mut rng),
            yaw_rad: yaw + 0.003,
            altitude_m: alt,
            sigma_north: 0.15,
            sigma_east: 0.15,
            sigma_yaw: 0.2f64.to_radians(),
            depth_m: f64::NAN,
            sigma_depth: f64::NAN,
            sigma_altitude: f64::NAN,
            roll_pitch_rad: [0.0; 2],
            dead_reckoning: [f64::NAN; 2],
        });
        truth.push(w);
    }
    (poses, truth)
}

/// RMS distance, after the best 2-D similarity, between a 5×5 grid of each image's pixels placed by `est`
/// and by the truth, metres.
fn rms_after_similarity(est: &[Matrix3<f64>], truth: &[Matrix3<f64>], k_inv: &Matrix3<f64>) -> f64 {
    let cam = camera();
    let mut pairs = Vec::new();
    for (e, t) in est.iter().zip(truth) {
        for gy in 0..5 {
            for gx in 0..5 {
                let p = [
                    gx as f64 / 4.0 * (cam.width - 1) as f64,
                    gy as f64 / 4.0 * (cam.height - 1) as f64,
                ];
                let a = mosaic::homography::apply(e, p);
                let b = mosaic::homography::apply(&(t * k_inv), p);
                pairs.push((a, b));
            }
        }
    }
    // Similarity b ≈ s R a + t in complex form: b = z a + c, least squares.
    let n = pairs.len() as f64;
    let (ma, mb) = pairs.iter().fold(([0.0; 2], [0.0; 2]), |(ma, mb), (a, b)| {
        (
            [ma[0] + a[0] / n, ma[1] + a[1] / n],
            [mb[0] + b[0] / n, mb[1] + b[1] / n],
        )
    });
    let (mut num_re, mut num_im, mut den) = (0.0, 0.0, 0.0);
    for (a, b) in &pairs {
        let (ax, ay, bx, by) = (a[0] - ma[0], a[1] - ma[1], b[0] - mb[0], b[1] - mb[1]);
        num_re += bx * ax + by * ay;
        num_im += by * ax - bx * ay;
        den += ax * ax + ay * ay;
    }
    let (zr, zi) = (num_re / den, num_im / den);
    let ss: f64 = pairs
        .iter()
        .map(|(a, b)| {
            let (ax, ay) = (a[0] - ma[0], a[1] - ma[1]);
            let (px, py) = (zr * ax - zi * ay + mb[0], zi * ax + zr * ay + mb[1]);
            (px - b[0]).powi(2) + (py - b[1]).powi(2)
        })
        .sum();
    (ss / n).sqrt()
}

#[test]
fn a_faint_bottom_links_every_consecutive_pair_to_millimetres() {
    let dir = std::env::temp_dir().join(format!("inspecsub-reg-faint-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (poses, truth) = faint_leg(&dir);
    let cam = camera();
    let k_inv = mosaic::register::camera_matrix(&cam).try_inverse().unwrap();
    let run = |cfg: &RegisterConfig| {
        let reg = register(&poses, &cam, cfg, &|_| {}).unwrap();
        let cons = reg
            .pairs
            .iter()
            .filter(|p| p.kind == PairKind::Consecutive)
            .count();
        let est: Vec<Matrix3<f64>> = reg.placements.iter().map(|p| p.image_to_world).collect();
        (cons, rms_after_similarity(&est, &truth, &k_inv), reg)
    };
    // What the registration did before: an absolute gate only, a fixed SURF threshold, no search.
    let before = RegisterConfig {
        relative_drift: 0.0,
        search_fallback: false,
        surf: mosaic::features::SurfConfig {
            hessian_floor: mosaic::features::SurfConfig::default().hessian_threshold,
            ..Default::default()
        },
        ..RegisterConfig::default()
    };
    let (cons_before, rms_before, _) = run(&before);
    let (cons, rms, reg) = run(&RegisterConfig::default());
    let nav: Vec<Matrix3<f64>> = poses
        .iter()
        .map(|p| mosaic::register::nav_similarity(p, &cam) * k_inv)
        .collect();
    let rms_nav = rms_after_similarity(&nav, &truth, &k_inv);
    eprintln!(
        "consecutive pairs: {cons}/9 (before: {cons_before}/9); rms after similarity {:.2} mm (before {:.2} mm, \
         navigation {:.2} mm); pairs {:?}",
        rms * 1e3,
        rms_before * 1e3,
        rms_nav * 1e3,
        reg.pairs
            .iter()
            .map(|p| (p.i, p.j, p.matches, p.inliers))
            .collect::<Vec<_>>()
    );
    assert_eq!(cons, 9, "every consecutive pair registers");
    assert!(
        cons_before < 5,
        "the faint bottom defeats features alone ({cons_before}/9 linked)"
    );
    assert!(reg.stats.unconstrained.is_empty());
    // Each pair against the truth: the middle of A lands within a pixel of where it belongs in B, the
    // corners (where only the weak perspective terms reach) within a few.
    let kk = mosaic::register::camera_matrix(&cam);
    for p in &reg.pairs {
        let h = Matrix3::from_row_slice(&p.homography);
        let t = kk * truth[p.j].try_inverse().unwrap() * truth[p.i] * k_inv;
        let err = [
            [159.5, 119.5],
            [0.0, 0.0],
            [319.0, 0.0],
            [319.0, 239.0],
            [0.0, 239.0],
        ]
        .map(|c| {
            let (a, b) = (mosaic::homography::apply(&h, c), mosaic::homography::apply(&t, c));
            (a[0] - b[0]).hypot(a[1] - b[1])
        });
        eprintln!(
            "pair {}-{}: errors vs truth (centre, corners) {err:.2?} px",
            p.i, p.j
        );
        assert!(
            err[0] < 1.0,
            "pair {}-{}: centre off by {:.2} px",
            p.i,
            p.j,
            err[0]
        );
        assert!(err.iter().all(|e| *e < 4.0), "pair {}-{}: {err:?} px", p.i, p.j);
    }
    // The chain of ten (ground sampling ≈ 3.6 mm/px): within a centimetre after the best similarity,
    // though pair errors add up along it (this test's navigation is nearly perfect relative to itself).
    assert!(rms < 0.01, "rms after similarity {:.2} mm", rms * 1e3);
    std::fs::remove_dir_all(&dir).ok();
}
