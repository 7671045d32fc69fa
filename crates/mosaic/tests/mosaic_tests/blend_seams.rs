//! Blending against truth: views of a known texture rendered with different gains, vignetting and a
//! synthetic spot pattern, placed by their true homographies. The blended mosaic must lose its seams,
//! match the texture, and come out the same tiled or in one piece.

use inspecsub_mosaic as mosaic;
use mosaic::ImagePlacement;
use mosaic::blend::{BlendConfig, BlendInputs, MemoryImages, MosaicGrid, blend_to_memory, seam_step};
use mosaic::lighting::{FlatFieldConfig, FlatFieldEstimator};
use nalgebra::Matrix3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;
use types::CameraModel;

use crate::small_camera;

fn camera() -> CameraModel {
    small_camera::small_camera(-0.05)
}

/// The true bottom: linear albedo 40–200 at {W} (north, east) metres; smooth enough to sample.
fn albedo(n: f64, e: f64) -> f64 {
    let v = (n * 9.0).sin() * (e * 7.0).cos()
        + 0.6 * (n * 23.0 + e * 17.0).sin()
        + 0.4 * (e * 31.0 - n * 5.0).cos();
    120.0 + 40.0 * v
}

/// Undistorted pixel → {W} for a camera at (north, east) looking down from `alt` with yaw `yaw`
/// (image up = vehicle bow, image right = starboard).
fn placement(cam: &CameraModel, north: f64, east: f64, yaw: f64, alt: f64) -> Matrix3<f64> {
    let k = Matrix3::new(
        0.0,
        -alt / cam.fy,
        alt * cam.cy / cam.fy,
        alt / cam.fx,
        0.0,
        -alt * cam.cx / cam.fx,
        0.0,
        0.0,
        1.0,
    );
    let (s, c) = yaw.sin_cos();
    Matrix3::new(c, -s, north, s, c, east, 0.0, 0.0, 1.0) * k
}

/// Renders a view: distorted pixel → undistorted → {W} → albedo × gain × light(u, v).
fn render(
    cam: &CameraModel,
    h: &Matrix3<f64>,
    gain: f64,
    light: &dyn Fn(f64, f64) -> f64,
) -> image::GrayImage {
    image::GrayImage::from_fn(cam.width, cam.height, |u, v| {
        let (xn, yn) = cam.unproject_normalised(u as f64, v as f64);
        let p = h * nalgebra::Vector3::new(cam.cx + cam.fx * xn, cam.cy + cam.fy * yn, 1.0);
        let val = albedo(p.x / p.z, p.y / p.z) * gain * light(u as f64, v as f64);
        image::Luma([val.round().clamp(0.0, 255.0) as u8])
    })
}

struct Scene {
    placements: Vec<ImagePlacement>,
    images: MemoryImages,
}

fn scene(poses: &[(f64, f64, f64)], gains: &[f64], light: &dyn Fn(usize, f64, f64) -> f64) -> Scene {
    let cam = camera();
    let mut placements = Vec::new();
    let mut images = Vec::new();
    for (i, (&(n, e, yaw), &g)) in poses.iter().zip(gains).enumerate() {
        let h = placement(&cam, n, e, yaw, 1.5);
        images.push(render(&cam, &h, g, &|u, v| light(i, u, v)));
        placements.push(ImagePlacement {
            file: PathBuf::from(format!("img{i}.png")),
            time: i as f64,
            image_to_world: h,
            camera: None,
        });
    }
    Scene {
        placements,
        images: MemoryImages(images),
    }
}

/// A grid at the cameras' ground sampling distance (1 cm) over the given {W} box.
fn grid(n0: f64, n1: f64, e0: f64, e1: f64) -> MosaicGrid {
    let px = 0.01;
    MosaicGrid::north_up(
        n1,
        e0,
        px,
        ((e1 - e0) / px).ceil() as usize,
        ((n1 - n0) / px).ceil() as usize,
    )
}

fn truth_log(g: &MosaicGrid) -> Vec<f32> {
    let mut t = vec![0.0f32; g.width * g.height];
    for r in 0..g.height {
        for c in 0..g.width {
            let (n, e) = g.world(c as f64, r as f64);
            t[r * g.width + c] = (albedo(n, e) + 1.0).ln() as f32;
        }
    }
    t
}

/// RMS of `a − truth` in log space after removing the best constant (= the best global gain).
fn rms_after_gain(a: &[f32], truth: &[f32]) -> f64 {
    let pairs: Vec<(f64, f64)> = a
        .iter()
        .zip(truth)
        .filter(|(v, _)| v.is_finite())
        .map(|(&v, &t)| (v as f64, t as f64))
        .collect();
    let off = pairs.iter().map(|(v, t)| v - t).sum::<f64>() / pairs.len() as f64;
    (pairs.iter().map(|(v, t)| (v - t - off).powi(2)).sum::<f64>() / pairs.len() as f64).sqrt()
}

fn vignette(strength: f64) -> impl Fn(f64, f64) -> f64 {
    move |u, v| {
        let (dx, dy) = ((u - 79.5) / 80.0, (v - 59.5) / 60.0);
        1.0 - strength * (dx * dx + dy * dy) / 2.0
    }
}

#[test]
fn two_views_with_different_gains_blend_without_a_seam_and_match_the_texture() {
    // Two views 0.7 m apart east (footprint 1.6 m × 1.2 m): half overlap.
    let poses = [(0.0, 0.0, 0.0), (0.05, 0.8, 0.08)];
    let gains = [0.7, 1.25];
    let vig = [vignette(0.15), vignette(0.25)];
    let s = scene(&poses, &gains, &|i, u, v| vig[i](u, v));
    let g = grid(-0.55, 0.55, -0.7, 1.5);
    let config = BlendConfig {
        compensate_lighting: false,
        ..BlendConfig::default()
    };
    let out = blend_to_memory(
        BlendInputs {
            placements: &s.placements,
            camera: &camera(),
            source: &s.images,
            grid: &g,
            config: &config,
            flat_field: None,
            relief: None,
        },
        &|_, _, _| {},
    )
    .unwrap();
    assert_eq!(out.stats.coarse_factor, 1);
    assert_eq!(out.stats.images_used, 2);
    let before = seam_step(&out.composite, &out.labels, g.width, g.height);
    let after = seam_step(&out.log, &out.labels, g.width, g.height);
    eprintln!(
        "seam step before blending {before:.4}, after {after:.4} ({:.1} % of it)",
        100.0 * after / before
    );
    assert!(
        before > 0.3,
        "the composite should show the exposure step, got {before}"
    );
    assert!(after < 0.2 * before, "seam step after {after} vs before {before}");
    let truth = truth_log(&g);
    let rms_comp = rms_after_gain(&out.composite, &truth);
    let rms_blend = rms_after_gain(&out.log, &truth);
    assert!(
        rms_blend < 0.06,
        "blended vs truth RMS {rms_blend} (log units ≈ relative)"
    );
    assert!(
        rms_blend < 0.3 * rms_comp,
        "blended {rms_blend} vs composite {rms_comp}"
    );
    // The 8-bit output covers exactly the composite's coverage.
    assert!(
        out.alpha
            .iter()
            .zip(&out.labels)
            .all(|(&a, &l)| (a == 255) == (l != mosaic::blend::NO_LABEL))
    );
}

#[test]
fn zero_seam_gradients_also_remove_the_step() {
    let poses = [(0.0, 0.0, 0.0), (0.0, 0.8, 0.0)];
    let s = scene(&poses, &[0.8, 1.2], &|_, _, _| 1.0);
    let g = grid(-0.55, 0.55, -0.7, 1.5);
    let config = BlendConfig {
        compensate_lighting: false,
        seam_gradients: mosaic::blend::SeamGradients::Zero,
        ..BlendConfig::default()
    };
    let out = blend_to_memory(
        BlendInputs {
            placements: &s.placements,
            camera: &camera(),
            source: &s.images,
            grid: &g,
            config: &config,
            flat_field: None,
            relief: None,
        },
        &|_, _, _| {},
    )
    .unwrap();
    let before = seam_step(&out.composite, &out.labels, g.width, g.height);
    let after = seam_step(&out.log, &out.labels, g.width, g.height);
    eprintln!(
        "seam step before blending {before:.4}, after {after:.4} ({:.1} % of it)",
        100.0 * after / before
    );
    assert!(after < 0.2 * before, "seam step after {after} vs before {before}");
}

/// The two spots: bright blobs left and right of the centre over a dim floor, fixed in the image.
fn spots(u: f64, v: f64) -> f64 {
    let blob = |cu: f64, cv: f64| (-((u - cu).powi(2) + (v - cv).powi(2)) / (2.0 * 45.0f64.powi(2))).exp();
    0.4 + 0.6 * blob(40.0, 60.0) + 0.6 * blob(120.0, 55.0)
}

#[test]
fn flat_field_recovers_the_albedo_under_the_spots() {
    let cam = camera();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut est = FlatFieldEstimator::new(FlatFieldConfig::default()).unwrap();
    let mut views = Vec::new();
    for _ in 0..150 {
        let h = placement(
            &cam,
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
            rng.random_range(-3.1..3.1),
            1.5,
        );
        let img = render(&cam, &h, 1.0, &spots);
        est.add(img.as_raw(), 160, 120).unwrap();
        views.push((h, img));
    }
    let flat = est.finish();
    assert_eq!(flat.images, 150);
    // Each view, compensated, must equal the albedo up to one constant; uncompensated it is far off.
    let (mut worst_after, mut best_before) = (0.0f64, f64::MAX);
    for (h, img) in views.iter().take(10) {
        let comp = flat.compensate_log(img.as_raw(), 160, 120);
        let raw: Vec<f32> = img.as_raw().iter().map(|&p| (p as f32 + 1.0).ln()).collect();
        let mut truth = Vec::new();
        for v in 0..120u32 {
            for u in 0..160u32 {
                let (xn, yn) = cam.unproject_normalised(u as f64, v as f64);
                let p = h * nalgebra::Vector3::new(cam.cx + cam.fx * xn, cam.cy + cam.fy * yn, 1.0);
                truth.push((albedo(p.x / p.z, p.y / p.z) + 1.0).ln() as f32);
            }
        }
        worst_after = worst_after.max(rms_after_gain(&comp, &truth));
        best_before = best_before.min(rms_after_gain(&raw, &truth));
    }
    assert!(best_before > 0.15, "the spots should be strong: {best_before}");
    eprintln!("flat field: before {best_before} after {worst_after}");
    assert!(
        worst_after < 0.03,
        "compensated RMS {worst_after} (uncompensated {best_before})"
    );
}

/// A 3 × 2 block of views with scattered gains, blended in one piece and tiled.
fn block() -> (Scene, MosaicGrid) {
    let mut poses = Vec::new();
    for row in 0..2 {
        for col in 0..3 {
            poses.push((
                -(row as f64) * 0.8,
                col as f64 * 1.1,
                0.05 * (row * 3 + col) as f64 - 0.1,
            ));
        }
    }
    let gains = [0.8, 1.1, 0.95, 1.25, 0.7, 1.0];
    (
        scene(&poses, &gains, &|_, u, v| vignette(0.1)(u, v)),
        grid(-1.45, 0.65, -0.85, 3.05),
    )
}

#[test]
fn tiled_blend_matches_the_single_piece_blend() {
    let (s, g) = block();
    let base = BlendConfig {
        compensate_lighting: false,
        ..BlendConfig::default()
    };
    let run = |config: &BlendConfig| {
        blend_to_memory(
            BlendInputs {
                placements: &s.placements,
                camera: &camera(),
                source: &s.images,
                grid: &g,
                config,
                flat_field: None,
                relief: None,
            },
            &|_, _, _| {},
        )
        .unwrap()
    };
    let whole = run(&base);
    assert_eq!(whole.stats.coarse_factor, 1);
    let tiled = run(&BlendConfig {
        tile_px: 96,
        margin_px: 32,
        coarse_max_px: g.width * g.height / 12,
        ..base.clone()
    });
    assert_eq!(tiled.stats.coarse_factor, 4);
    assert!(tiled.stats.tiles >= 12, "{} tiles", tiled.stats.tiles);
    let diff = rms_after_gain(&tiled.log, &whole.log);
    eprintln!("tiled: diff {diff} stats {:?}", tiled.stats);
    let change = rms_after_gain(&whole.composite, &whole.log);
    assert!(
        diff < 0.1 * change && diff < 0.01,
        "tiled vs whole RMS {diff}, blending changed {change}"
    );
    let seam_tiled = seam_step(&tiled.log, &tiled.labels, g.width, g.height);
    let seam_comp = seam_step(&tiled.composite, &tiled.labels, g.width, g.height);
    assert!(
        seam_tiled < 0.2 * seam_comp,
        "tiled seams {seam_tiled} vs composite {seam_comp}"
    );
    let truth = truth_log(&g);
    assert!(rms_after_gain(&tiled.log, &truth) < 0.06);
}

#[test]
fn an_unreadable_image_is_left_out_and_named() {
    let (mut s, g) = block();
    s.images.0.truncate(5); // image 5 is "missing"
    let config = BlendConfig {
        compensate_lighting: false,
        ..BlendConfig::default()
    };
    let out = blend_to_memory(
        BlendInputs {
            placements: &s.placements,
            camera: &camera(),
            source: &s.images,
            grid: &g,
            config: &config,
            flat_field: None,
            relief: None,
        },
        &|_, _, _| {},
    )
    .unwrap();
    assert_eq!(out.stats.images_used, 5);
    assert_eq!(out.stats.images_skipped.len(), 1);
    assert_eq!(out.stats.images_skipped[0].0, PathBuf::from("img5.png"));
}
