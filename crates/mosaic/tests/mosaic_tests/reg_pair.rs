//! Pairwise registration against synthetic truth: SURF repeatability, pair homography accuracy after direct
//! refinement, RANSAC against injected outliers.

use inspecsub_mosaic as mosaic;

use crate::reg_common;

use mosaic::features::{FeatureDetector, Surf, SurfConfig, Undistorter};
use mosaic::homography::{Correspondence, HomographyEstimator, apply, dlt};
use mosaic::ransac::{Msac, RansacConfig, UniformSampler, ransac};
use mosaic::register::{PreparedImage, RegisterConfig, register_pair};
use nalgebra::Matrix3;
use reg_common::*;

fn seabed() -> Seabed {
    Seabed::new(900, 900, 7, -0.9, -0.9)
}

/// Truth homography A → B in undistorted pixels.
fn truth_h(wa: &Matrix3<f64>, wb: &Matrix3<f64>) -> Matrix3<f64> {
    let cam = camera();
    k(&cam) * wb.try_inverse().unwrap() * wa * k(&cam).try_inverse().unwrap()
}

fn prepare(img: &mosaic::features::GrayImage, cfg: &RegisterConfig) -> PreparedImage {
    let und = Undistorter::new(&camera());
    PreparedImage::new(img, Some(&und), &Surf::new(cfg.surf.clone()), cfg).unwrap()
}

fn small_image_config() -> RegisterConfig {
    RegisterConfig {
        surf: SurfConfig {
            initial_step: 1,
            ..SurfConfig::default()
        },
        ..RegisterConfig::default()
    }
}

#[test]
fn surf_keypoints_are_repeatable_under_rotation_and_scale() {
    let bed = seabed();
    let cam = camera();
    let cfg = small_image_config();
    let wa = true_world_from_normalised(0.0, 0.0, 0.0, 1.0, [0.0, 0.0]);
    // 30° of yaw and 15% closer: rotation and scale change together.
    let wb = true_world_from_normalised(0.05, -0.03, 30f64.to_radians(), 0.87, [0.0, 0.0]);
    let a = prepare(&render(&bed, &cam, &wa, Water::default(), 1), &cfg);
    let b = prepare(&render(&bed, &cam, &wb, Water::default(), 2), &cfg);
    let h = truth_h(&wa, &wb);
    let (mut visible, mut repeated) = (0, 0);
    for ka in &a.features.keypoints {
        let p = apply(&h, [ka.x, ka.y]);
        let margin = 20.0;
        if p[0] < margin || p[1] < margin || p[0] > 320.0 - margin || p[1] > 240.0 - margin {
            continue;
        }
        visible += 1;
        let scale_ratio = 1.0 / 0.87;
        if b.features.keypoints.iter().any(|kb| {
            let d2 = (kb.x - p[0]).powi(2) + (kb.y - p[1]).powi(2);
            let s = kb.scale / (ka.scale * scale_ratio);
            d2 < 2.5f64.powi(2) && (0.7..1.43).contains(&s)
        }) {
            repeated += 1;
        }
    }
    let rep = repeated as f64 / visible as f64;
    eprintln!(
        "repeatability {rep:.3} ({repeated}/{visible}), features A {} B {}",
        a.features.len(),
        b.features.len()
    );
    assert!(visible > 80, "only {visible} keypoints in the common area");
    assert!(rep >= 0.6, "repeatability {rep:.3}");
}

#[test]
fn pair_homography_is_within_half_a_pixel_of_truth_after_direct_refinement() {
    let bed = seabed();
    let cam = camera();
    let cfg = small_image_config();
    let mut errors_feat = Vec::new();
    let mut errors_direct = Vec::new();
    // Three pairs with 55–70% overlap, some yaw and a tilted second view.
    let cases = [
        ((0.0, 0.0, 0.0, 1.0), (0.30, 0.05, 0.05, 1.02), [0.0, 0.0]),
        ((0.1, -0.2, 0.4, 0.95), (0.2, 0.1, 0.5, 0.95), [0.02, -0.03]),
        ((-0.2, 0.2, -0.3, 1.05), (-0.05, 0.0, -0.2, 1.0), [-0.03, 0.0]),
    ];
    for (k, (pa, pb, tilt)) in cases.iter().enumerate() {
        let wa = true_world_from_normalised(pa.0, pa.1, pa.2, pa.3, [0.0, 0.0]);
        let wb = true_world_from_normalised(pb.0, pb.1, pb.2, pb.3, *tilt);
        let a = prepare(&render(&bed, &cam, &wa, Water::default(), 10 + k as u64), &cfg);
        let b = prepare(&render(&bed, &cam, &wb, Water::default(), 20 + k as u64), &cfg);
        let truth = truth_h(&wa, &wb);
        let corner_err = |h: &Matrix3<f64>| {
            let mut e: Vec<f64> = [[0.0, 0.0], [319.0, 0.0], [319.0, 239.0], [0.0, 239.0]]
                .iter()
                .map(|&c| {
                    let (p, q) = (apply(h, c), apply(&truth, c));
                    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
                })
                .collect();
            e.sort_by(f64::total_cmp);
            (e[1] + e[2]) / 2.0
        };
        let no_direct = RegisterConfig {
            direct_refinement: false,
            ..cfg.clone()
        };
        let rf = register_pair(&a, &b, None, &no_direct, 1).expect("feature registration");
        let rd = register_pair(&a, &b, None, &cfg, 1).expect("registration");
        eprintln!(
            "case {k}: {} matches, {} inliers, median corner error features {:.3} px, direct {:.3} px (refined: {})",
            rd.matches,
            rd.inliers,
            corner_err(&rf.homography),
            corner_err(&rd.homography),
            rd.direct_refined
        );
        errors_feat.push(corner_err(&rf.homography));
        errors_direct.push(corner_err(&rd.homography));
    }
    errors_direct.sort_by(f64::total_cmp);
    assert!(errors_direct[1] <= 0.5, "median corner error {errors_direct:?}");
    assert!(errors_direct.iter().all(|&e| e < 1.0), "{errors_direct:?}");
}

/// The paper's camera at full size, where the direct refinement works on a subset of strong-gradient
/// pixels at full resolution rather than on every pixel.
#[test]
fn full_size_pairs_are_within_half_a_pixel_of_truth() {
    let bed = Seabed::new(1300, 1100, 3, -1.2, -1.3);
    let cam = types::CameraModel::ictineu_downward();
    let cfg = RegisterConfig::default();
    let und = Undistorter::new(&cam);
    let surf = Surf::new(cfg.surf.clone());
    let kk = k(&cam);
    // 50–60% overlap along and across track, with yaw and a tilted second view.
    let cases = [
        ((0.0, 0.0, 0.0), (0.45, 0.05, 0.08), [0.01, 0.0]),
        ((0.1, 0.0, 0.3), (0.0, 0.6, 0.25), [0.0, -0.015]),
        ((-0.1, 0.2, -0.2), (0.3, -0.1, -0.1), [-0.01, 0.01]),
    ];
    let mut errors = Vec::new();
    for (n, (pa, pb, tilt)) in cases.iter().enumerate() {
        let wa = true_world_from_normalised(pa.0, pa.1, pa.2, 1.5, [0.0, 0.0]);
        let wb = true_world_from_normalised(pb.0, pb.1, pb.2, 1.5, *tilt);
        let seed = 40 + 2 * n as u64;
        let a = PreparedImage::new(
            &render(&bed, &cam, &wa, Water::default(), seed),
            Some(&und),
            &surf,
            &cfg,
        )
        .unwrap();
        let b = PreparedImage::new(
            &render(&bed, &cam, &wb, Water::default(), seed + 1),
            Some(&und),
            &surf,
            &cfg,
        )
        .unwrap();
        let truth = kk * wb.try_inverse().unwrap() * wa * kk.try_inverse().unwrap();
        let r = register_pair(&a, &b, None, &cfg, 1).expect("registration");
        let (w, h) = ((cam.width - 1) as f64, (cam.height - 1) as f64);
        let mut e: Vec<f64> = [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]
            .iter()
            .map(|&c| {
                let (p, q) = (apply(&r.homography, c), apply(&truth, c));
                (p[0] - q[0]).hypot(p[1] - q[1])
            })
            .collect();
        e.sort_by(f64::total_cmp);
        eprintln!(
            "full-size case {n}: {} inliers, corner errors {e:.3?} px (refined: {})",
            r.inliers, r.direct_refined
        );
        errors.push((e[1] + e[2]) / 2.0);
    }
    errors.sort_by(f64::total_cmp);
    assert!(errors[1] <= 0.5, "median corner errors {errors:?}");
    assert!(errors.iter().all(|&e| e < 1.0), "{errors:?}");
}

#[test]
fn ransac_rejects_injected_outliers() {
    let truth = Matrix3::new(0.96, -0.2, 40.0, 0.21, 0.97, -15.0, 1e-4, 2e-4, 1.0);
    let mut rng = 12345u64;
    let mut next = || {
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (rng >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut data = Vec::new();
    for _ in 0..120 {
        let a = [next() * 320.0, next() * 240.0];
        let mut b = apply(&truth, a);
        b[0] += (next() - 0.5) * 0.6;
        b[1] += (next() - 0.5) * 0.6;
        data.push(Correspondence { a, b });
    }
    // 45% outliers: random pairs that look like matches.
    for _ in 0..100 {
        data.push(Correspondence {
            a: [next() * 320.0, next() * 240.0],
            b: [next() * 320.0, next() * 240.0],
        });
    }
    let r = ransac(
        &HomographyEstimator,
        &Msac {
            threshold_sq: 2.0 * 2.0 * 2.0,
        },
        &mut UniformSampler::new(9),
        &data,
        &RansacConfig::default(),
    )
    .unwrap();
    let false_in = r.inliers[120..].iter().filter(|k| **k).count();
    let true_in = r.inliers[..120].iter().filter(|k| **k).count();
    assert!(true_in >= 115, "{true_in} of 120 true matches kept");
    assert!(false_in <= 3, "{false_in} outliers accepted");
    let inl: Vec<Correspondence> = data
        .iter()
        .zip(&r.inliers)
        .filter(|(_, k)| **k)
        .map(|(c, _)| *c)
        .collect();
    let h = dlt(&inl).unwrap();
    let e = apply(&h, [160.0, 120.0]);
    let t = apply(&truth, [160.0, 120.0]);
    assert!(((e[0] - t[0]).powi(2) + (e[1] - t[1]).powi(2)).sqrt() < 0.3);
}

#[test]
fn a_textureless_pair_fails_cleanly() {
    let cfg = small_image_config();
    let flat = mosaic::features::GrayImage::from_fn(320, 240, |x, _| 0.5 + 1e-4 * x as f32);
    let a = prepare(&flat, &cfg);
    let r = register_pair(&a, &a.clone(), None, &cfg, 1);
    assert!(r.is_err());
    let _ = Surf::default().name();
}
