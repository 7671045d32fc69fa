//! The turbid-water camera against what physics and the paper say: brightness falls with altitude, the
//! Mequinenza water veils the bottom beyond about a metre (paper §6: visibility 40–80 cm), clear water
//! does not; renders are reproducible; the mussels of the truth are dark in the pictures.

use inspecsub_sim::camera::{RenderConfig, Renderer, VehiclePose, project};
use inspecsub_sim::world::{Area, Seabed, SeabedConfig};
use nalgebra::Vector3;
use types::CameraModel;

fn small_camera() -> CameraModel {
    let c = CameraModel::ictineu_downward();
    CameraModel {
        width: 192,
        height: 144,
        fx: c.fx / 4.0,
        fy: c.fy / 4.0,
        cx: 95.5,
        cy: 71.5,
        ..c
    }
}

fn seabed(seed: u64) -> Seabed {
    let cfg = SeabedConfig {
        area: Area::centred(0.0, 0.0, 4.0, 4.0),
        ..SeabedConfig::mequinenza()
    };
    Seabed::generate(&cfg, seed).unwrap()
}

/// Vehicle pose putting the camera `range` metres above the bottom at (x, y).
fn above(seabed: &Seabed, cam: &CameraModel, x: f64, y: f64, range: f64) -> VehiclePose {
    VehiclePose::level(x, y, seabed.height_at(x, y) - range - cam.offset_m[2], 0.4)
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

#[test]
fn brightness_falls_with_altitude_and_the_bottom_is_veiled_beyond_a_metre() {
    let sb = seabed(3);
    let cam = small_camera();
    let r = Renderer::new(&cam, &RenderConfig::mequinenza()).unwrap();
    let mut last_signal = f32::INFINITY;
    let mut ratios = Vec::new();
    for range in [0.3, 0.45, 0.6, 0.8, 1.0, 1.3, 1.8] {
        let lin = r.render_linear(&sb, &above(&sb, &cam, 0.3, -0.2, range));
        // The central third of the picture, where both spots overlap.
        let mut sig = Vec::new();
        let mut ratio = Vec::new();
        for v in 48..96 {
            for u in 64..128 {
                let k = v * lin.width + u;
                sig.push(lin.signal[k]);
                ratio.push(lin.signal[k] / lin.veil[k]);
            }
        }
        let (s, q) = (median(sig), median(ratio));
        eprintln!("range {range}: signal {s:.5} signal/veil {q:.3}");
        assert!(
            s < last_signal,
            "signal must fall with altitude: {s} after {last_signal} at {range} m"
        );
        last_signal = s;
        ratios.push((range, q));
    }
    for (range, q) in ratios {
        if range <= 0.45 {
            assert!(
                q > 1.5,
                "at {range} m the bottom should outshine the veil: signal/veil {q}"
            );
        }
        if range >= 1.3 {
            assert!(
                q < 0.1,
                "at {range} m the bottom should be lost in the veil: signal/veil {q}"
            );
        }
    }
    // The 8-bit picture of a high pass is grey and flat: its bottom texture drowns in noise.
    let img = r.render(&sb, &above(&sb, &cam, 0.3, -0.2, 1.8), 1);
    let mean = img.as_raw().iter().map(|&v| v as f64).sum::<f64>() / img.as_raw().len() as f64;
    eprintln!("mean grey at 1.8 m: {mean:.1}");
    assert!(mean > 10.0 && mean < 120.0, "veiled picture mean {mean}");
}

#[test]
fn clear_water_keeps_the_bottom_visible_at_two_metres() {
    let sb = seabed(3);
    let cam = small_camera();
    let r = Renderer::new(&cam, &RenderConfig::clear()).unwrap();
    let lin = r.render_linear(&sb, &above(&sb, &cam, 0.3, -0.2, 2.0));
    let k = 72 * lin.width + 96;
    assert!(
        lin.signal[k] > 3.0 * lin.veil[k],
        "signal {} veil {}",
        lin.signal[k],
        lin.veil[k]
    );
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_another_seed_other_noise() {
    let cam = small_camera();
    let r = Renderer::new(&cam, &RenderConfig::mequinenza()).unwrap();
    let (a, b) = (seabed(11), seabed(11));
    assert_eq!(a.mussels(), b.mussels());
    let pose = above(&a, &cam, -0.4, 0.6, 0.5);
    let img1 = r.render(&a, &pose, 42);
    let img2 = r.render(&b, &pose, 42);
    assert_eq!(img1.as_raw(), img2.as_raw());
    // Rendering from another thread pool size must not change a byte.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let img3 = pool.install(|| r.render(&a, &pose, 42));
    assert_eq!(img1.as_raw(), img3.as_raw());
    let other_noise = r.render(&a, &pose, 43);
    assert_ne!(img1.as_raw(), other_noise.as_raw());
    let other_world = seabed(12);
    assert_ne!(other_world.mussels(), a.mussels());
    assert_ne!(r.render(&other_world, &pose, 42).as_raw(), img1.as_raw());
}

#[test]
fn mussels_are_dark_where_the_truth_says() {
    let sb = seabed(5);
    let cam = small_camera();
    let r = Renderer::new(&cam, &RenderConfig::mequinenza()).unwrap();
    // Visit the largest colonies' mussels: camera 0.45 m above each of a few of them.
    let mut checked = 0;
    let mut darker = 0;
    let all_big: Vec<_> = sb.mussels().iter().filter(|m| m.diameter_m > 0.018).collect();
    let big: Vec<_> = all_big.iter().step_by((all_big.len() / 8).max(1)).collect();
    assert!(big.len() >= 5, "too few large mussels: {}", big.len());
    for m in big {
        let pose = above(&sb, &cam, m.x, m.y, 0.45);
        let img = r.render(&sb, &pose, 7);
        for other in sb.mussels() {
            let Some((u, v)) = project(&cam, &pose, &Vector3::new(other.x, other.y, other.z)) else {
                continue;
            };
            // Skip shells hidden by relief, near the border, or touching a neighbour.
            let hit = sb.intersect_ray(
                &(pose.position() + Vector3::from(cam.offset_m)),
                &(Vector3::new(other.x, other.y, other.z) - pose.position() - Vector3::from(cam.offset_m)),
                1.0 - 1e-3,
            );
            let crowded = sb
                .mussels()
                .iter()
                .any(|o| o != other && (o.x - other.x).hypot(o.y - other.y) < 1.5 * other.diameter_m);
            if hit.is_some()
                || crowded
                || other.diameter_m < 0.015
                || !(12.0..180.0).contains(&u)
                || !(12.0..132.0).contains(&v)
            {
                continue;
            }
            // Pixel radius of the shell at this range.
            let px = other.diameter_m / 0.45 * cam.fx;
            let centre = img.get_pixel(u.round() as u32, v.round() as u32).0[0] as f64;
            let mut ring = Vec::new();
            for k in 0..16 {
                let a = k as f64 * std::f64::consts::TAU / 16.0;
                let (ru, rv) = (u + 1.3 * px * a.cos(), v + 1.3 * px * a.sin());
                ring.push(img.get_pixel(ru.round() as u32, rv.round() as u32).0[0] as f64);
            }
            ring.sort_by(f64::total_cmp);
            checked += 1;
            if centre < ring[8] - 5.0 {
                darker += 1;
            }
        }
    }
    eprintln!("{darker} of {checked} isolated mussels darker than their surroundings");
    assert!(checked >= 10, "only {checked} mussels checked");
    assert!(
        darker as f64 >= 0.85 * checked as f64,
        "{darker} of {checked} dark"
    );
}

/// Share of pixels at full scale.
fn saturated(img: &image::GrayImage) -> f64 {
    img.as_raw().iter().filter(|&&v| v == 255).count() as f64 / img.as_raw().len() as f64
}

#[test]
fn auto_exposure_keeps_a_low_pass_out_of_saturation_and_never_brightens_a_high_one() {
    let sb = seabed(3);
    let cam = small_camera();
    let mut auto_cfg = RenderConfig::mequinenza();
    auto_cfg.sensor.auto_exposure = true;
    let auto = Renderer::new(&cam, &auto_cfg).unwrap();
    let fixed = Renderer::new(&cam, &RenderConfig::mequinenza()).unwrap();
    // 0.3 m from the bottom (the vehicle at 0.55 m altitude): the fixed exposure clips the lit bottom.
    let low = above(&sb, &cam, 0.3, -0.2, 0.3);
    let (a, f) = (auto.render(&sb, &low, 5), fixed.render(&sb, &low, 5));
    eprintln!(
        "saturated at 0.3 m: auto {:.4}, fixed {:.4}",
        saturated(&a),
        saturated(&f)
    );
    assert!(saturated(&f) > 0.2, "the fixed exposure should clip here");
    assert!(
        saturated(&a) < 0.01,
        "auto exposure must hold the highlights below full scale"
    );
    // Far from the bottom nothing is too bright: auto exposure changes nothing (same noise seed).
    let high = above(&sb, &cam, 0.3, -0.2, 1.3);
    assert_eq!(auto.render(&sb, &high, 9), fixed.render(&sb, &high, 9));
}
