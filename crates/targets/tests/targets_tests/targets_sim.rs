//! Mussels of the simulator's Mequinenza bottom, photographed by its camera (lights, turbid water,
//! relief, sensor noise) and orthorectified onto a georeferenced raster at a mosaic's resolution, are
//! found with the precision and recall issue 7 asks for (≥ 0.9, ≥ 0.8).
//!
//! The raster is exact (each pixel is projected into the frame through the true relief), so the score
//! measures the detector alone (seed 7: precision 0.982, recall 0.823 with the closed-outline tests; 0.929, 0.837 before them); the whole chain (navigation and mosaic errors included) is measured on a
//! flown dive with `inspecsub targets`.

use inspecsub_targets::{Raster, TargetConfig, detect, erode_mask, score::match_pairs};
use nalgebra::Vector3;
use sim::camera::{RenderConfig, Renderer, VehiclePose, project};
use sim::world::{Area, Seabed, SeabedConfig};
use types::CameraModel;

/// Ground sampling distance of the test rasters (the demo's mosaic is at 0.6 mm/px).
const MPP: f64 = 0.0007;
/// Camera height above the bottom under it, m (the Mequinenza survey flies at 0.7 m).
const ALTITUDE_M: f64 = 0.7;

/// One frame over (north, east), orthorectified: grey, valid, the raster's north-west corner.
fn ortho_frame(
    seabed: &Seabed,
    renderer: &Renderer,
    north: f64,
    east: f64,
    yaw: f64,
    seed: u64,
) -> (Vec<f32>, Vec<bool>, usize, [f64; 2]) {
    let cam = renderer.camera().clone();
    let ground = seabed.height_at(north, east);
    let pose = VehiclePose::level(north, east, ground - ALTITUDE_M - cam.offset_m[2], yaw);
    let img = renderer.render(seabed, &pose, seed);
    let side = (0.75 / MPP) as usize;
    let corner = [north + 0.5 * side as f64 * MPP, east - 0.5 * side as f64 * MPP];
    let (iw, ih) = (img.width() as usize, img.height() as usize);
    let raw = img.as_raw();
    let mut grey = vec![0.0f32; side * side];
    let mut valid = vec![false; side * side];
    for r in 0..side {
        for c in 0..side {
            let (n, e) = (corner[0] - r as f64 * MPP, corner[1] + c as f64 * MPP);
            let p = Vector3::new(n, e, seabed.height_at(n, e));
            let Some((u, v)) = project(&cam, &pose, &p) else {
                continue;
            };
            if !(u >= 0.0 && v >= 0.0 && u < (iw - 1) as f64 && v < (ih - 1) as f64) {
                continue;
            }
            let (u0, v0) = (u.floor() as usize, v.floor() as usize);
            let (fu, fv) = ((u - u0 as f64) as f32, (v - v0 as f64) as f32);
            let at = |x: usize, y: usize| raw[y * iw + x] as f32;
            grey[r * side + c] = (1.0 - fv) * ((1.0 - fu) * at(u0, v0) + fu * at(u0 + 1, v0))
                + fv * ((1.0 - fu) * at(u0, v0 + 1) + fu * at(u0 + 1, v0 + 1));
            valid[r * side + c] = true;
        }
    }
    (grey, valid, side, corner)
}

// About 45 s in the dev profile on two loaded cores (seabed, five rendered frames, detection), over the
// suite's 20 s budget, hence ignored; run it with
// `cargo test -p inspecsub-targets --test targets_tests targets_sim:: -- --ignored --nocapture`
// (`TARGETS_SIM_SEED=N` for another bottom, `TARGETS_SIM_PNG=DIR` for overlays of each frame).
#[test]
#[ignore]
fn simulated_mussels_photographed_in_turbid_water_are_counted() {
    let cfg = SeabedConfig {
        area: Area::centred(0.0, 0.0, 8.0, 8.0),
        ..SeabedConfig::mequinenza()
    };
    let seed = std::env::var("TARGETS_SIM_SEED").map_or(7, |v| v.parse().unwrap());
    let seabed = Seabed::generate(&cfg, seed).unwrap();
    let renderer = Renderer::new(&CameraModel::ictineu_downward(), &RenderConfig::mequinenza()).unwrap();
    // Frames centred on colonies (the counting question) at least a frame apart, plus the bottom
    // between them (false detections on bare rock and algae).
    let mut centres: Vec<[f64; 2]> = Vec::new();
    for m in seabed.mussels() {
        if m.x.abs() < 3.0 && m.y.abs() < 3.0 && centres.iter().all(|c| (c[0] - m.x).hypot(c[1] - m.y) > 0.9)
        {
            centres.push([m.x, m.y]);
        }
        if centres.len() == 4 {
            break;
        }
    }
    assert!(centres.len() >= 3, "the seabed has too few colonies: {centres:?}");
    centres.push([1.1, -2.3]);
    let target = TargetConfig::default();
    let (mut tp, mut found, mut present) = (0, 0, 0);
    for (k, c) in centres.iter().enumerate() {
        let (grey, valid, side, corner) =
            ortho_frame(&seabed, &renderer, c[0], c[1], 0.4 * k as f64, 100 + k as u64);
        let raster = Raster {
            data: &grey,
            width: side,
            height: side,
            valid: Some(&valid),
            metres_per_pixel: MPP,
        };
        let det = detect(&raster, &target).unwrap();
        // Countable: the whole shell and its surroundings are in the frame.
        let margin = (target.max_diameter_m / MPP).ceil() as usize;
        let eroded = erode_mask(&valid, side, side, margin);
        let inside = |p: [f64; 2]| {
            let (r, c) = (
                ((corner[0] - p[0]) / MPP).round(),
                ((p[1] - corner[1]) / MPP).round(),
            );
            r >= 0.0
                && c >= 0.0
                && (r as usize) < side
                && (c as usize) < side
                && eroded[r as usize * side + c as usize]
        };
        let pts: Vec<[f64; 2]> = det
            .iter()
            .map(|d| [corner[0] - d.row * MPP, corner[1] + d.col * MPP])
            .filter(|p| inside(*p))
            .collect();
        let truth: Vec<[f64; 2]> = seabed
            .mussels()
            .iter()
            .map(|m| [m.x, m.y])
            .filter(|p| inside(*p))
            .collect();
        let m = match_pairs(&pts, &truth, target.max_diameter_m / 2.0).len();
        if let Ok(dir) = std::env::var("TARGETS_SIM_PNG") {
            let mut im = image::RgbImage::new(side as u32, side as u32);
            for (i, g) in grey.iter().enumerate() {
                let v = *g as u8;
                im.put_pixel((i % side) as u32, (i / side) as u32, image::Rgb([v, v, v]));
            }
            let mut put = |p: [f64; 2], col: [u8; 3]| {
                let (r, c) = ((corner[0] - p[0]) / MPP, (p[1] - corner[1]) / MPP);
                if r >= 0.0 && c >= 0.0 && (r as usize) < side && (c as usize) < side {
                    im.put_pixel(c as u32, r as u32, image::Rgb(col));
                }
            };
            for d in &det {
                let (a, b) = (d.diameter_m / 2.0, d.width_m / 2.0);
                let p0 = [corner[0] - d.row * MPP, corner[1] + d.col * MPP];
                for i in 0..48 {
                    let t = i as f64 / 48.0 * std::f64::consts::TAU;
                    let (u, v) = (a * t.cos(), b * t.sin());
                    let (sn, cs) = d.axis_rad.sin_cos();
                    put([p0[0] - (u * sn + v * cs), p0[1] + u * cs - v * sn], [255, 0, 0]);
                }
            }
            for t in &truth {
                for i in -3..=3 {
                    put([t[0] + i as f64 * MPP, t[1]], [0, 255, 0]);
                    put([t[0], t[1] + i as f64 * MPP], [0, 255, 0]);
                }
            }
            im.save(format!("{dir}/targets_sim_{k}.png")).unwrap();
        }
        eprintln!(
            "frame {k} at {c:?}: {} detections, {} shells, {m} matched",
            pts.len(),
            truth.len()
        );
        tp += m;
        found += pts.len();
        present += truth.len();
    }
    let (precision, recall) = (tp as f64 / found.max(1) as f64, tp as f64 / present.max(1) as f64);
    eprintln!("precision {precision:.3}, recall {recall:.3} ({tp} of {found} detections, {present} shells)");
    assert!(present >= 60, "only {present} shells in the frames");
    assert!(
        precision >= 0.9 && recall >= 0.8,
        "precision {precision:.3}, recall {recall:.3}"
    );
}
