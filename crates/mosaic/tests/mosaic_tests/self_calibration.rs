//! Unknown calibration: a user's images and navigation without `camera.toml`, the camera assumed from a
//! field of view 9 % off in focal length. With the bundle adjustment estimating the focal length, it
//! must come back to the true one, and the images' placements must land where the truth puts them.

use crate::reg_common;

use inspecsub_mosaic as mosaic;
use reg_common::{Seabed, Water, camera, render, save_png, temp_dir, true_world_from_normalised};

/// The survey's true camera (the test camera without its distortion: an uncalibrated pinhole) and
/// altitude, m.
const ALT: f64 = 0.5;

struct Run {
    /// The focal length the pipeline ended with, px.
    focal_px: f64,
    /// RMS distance of the placed images' corners and centres from where the truth puts them, m.
    placement_rms_m: f64,
}

/// Renders a 3-lane survey of a textured flat bottom, writes it as a user's `images.csv` and `nav.csv`
/// and runs the pipeline from a camera of horizontal field of view `hfov_deg`.
fn survey(dir: &std::path::Path, hfov_deg: f64, estimate_focal: bool) -> Run {
    let truth = types::CameraModel { k1: 0.0, ..camera() };
    let seabed = Seabed::new(700, 800, 7, -0.3, -0.4);
    let origin = types::Geodetic {
        latitude_deg: 41.4,
        longitude_deg: 0.35,
        height_m: 0.0,
    };
    let frame = geo::LocalFrame::new(origin);
    let mut nav = String::from("time,latitude,longitude,depth,altitude,yaw\n");
    let mut imgs = String::from("time,file\n");
    let mut poses = Vec::new();
    std::fs::create_dir_all(dir.join("img")).unwrap();
    for lane in 0..3 {
        for k in 0..8 {
            let i = lane * 8 + k;
            let along = if lane % 2 == 0 { k } else { 7 - k } as f64;
            let (n, e) = (0.07 * along, 0.22 * lane as f64);
            let g = frame.to_geodetic([n, e, 0.0]);
            nav.push_str(&format!(
                "{i},{:.10},{:.10},20,{ALT},0\n",
                g.latitude_deg, g.longitude_deg
            ));
            let view = true_world_from_normalised(n, e, 0.0, ALT, [0.0, 0.0]);
            save_png(
                &render(&seabed, &truth, &view, Water::default(), i as u64),
                &dir.join(format!("img/{i}.png")),
            );
            imgs.push_str(&format!("{i},img/{i}.png\n"));
            poses.push(view);
        }
    }
    std::fs::write(dir.join("nav.csv"), nav).unwrap();
    std::fs::write(dir.join("images.csv"), imgs).unwrap();
    let inputs = mosaic::inputs::user_inputs(
        &dir.join("images.csv"),
        &dir.join("nav.csv"),
        mosaic::inputs::CameraSource::FieldOfView(hfov_deg),
    )
    .unwrap();
    let mut config = mosaic::pipeline::MosaicConfig::default();
    config.grid.resolution_m = Some(0.004);
    config.register.bundle.estimate_focal = Some(estimate_focal);
    let out = dir.join(format!("out-{estimate_focal}/mosaic.tif"));
    let products = mosaic::pipeline::run(&inputs, &config, &out, &mut mosaic::pipeline::Quiet).unwrap();
    assert!(
        products.registration.stats.bundle.is_some(),
        "the bundle adjustment ran"
    );
    let placed = products
        .registration
        .camera
        .clone()
        .unwrap_or(inputs.camera.clone());
    // Corners and centre of every image: where the placement puts them against the truth.
    let (w, h) = (truth.width as f64 - 1.0, truth.height as f64 - 1.0);
    let mut sq = Vec::new();
    for (p, view) in products.registration.placements.iter().zip(&poses) {
        for (u, v) in [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h), (truth.cx, truth.cy)] {
            let got = mosaic::homography::apply(&p.image_to_world, [u, v]);
            let (xn, yn) = truth.unproject_normalised(u, v);
            let want = mosaic::homography::apply(view, [xn, yn]);
            sq.push((got[0] - want[0]).powi(2) + (got[1] - want[1]).powi(2));
        }
    }
    Run {
        focal_px: placed.fx,
        placement_rms_m: (sq.iter().sum::<f64>() / sq.len() as f64).sqrt(),
    }
}

#[test]
fn a_focal_length_nine_percent_off_is_estimated_back() {
    let truth = camera().fx;
    // The field of view of a focal length 9 % long.
    let hfov = 2.0 * (0.5 * 320.0 / (1.09 * truth)).atan().to_degrees();
    let dir = temp_dir("self-calibration");
    let held = survey(&dir, hfov, false);
    let est = survey(&dir, hfov, true);
    eprintln!(
        "held: focal {:.1} px, placements {:.2} mm RMS; estimated: focal {:.1} px, {:.2} mm RMS",
        held.focal_px,
        1e3 * held.placement_rms_m,
        est.focal_px,
        1e3 * est.placement_rms_m
    );
    assert!((held.focal_px / truth - 1.09).abs() < 1e-9);
    // Measured: 305.2 px held, 16.9 mm RMS; estimated 281.8 px (+0.6 %), 1.2 mm RMS.
    assert!(
        (est.focal_px / truth - 1.0).abs() < 0.015,
        "focal {} px, truth {truth} px",
        est.focal_px
    );
    assert!(held.placement_rms_m > 0.01 && est.placement_rms_m < 0.003);
    let _ = std::fs::remove_dir_all(&dir);
}
