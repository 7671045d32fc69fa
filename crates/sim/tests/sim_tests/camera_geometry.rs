//! The renderer's geometry against independent projective algebra: a flat bottom at a known pose must
//! look exactly like the analytic plane-to-image mapping of its texture, and relief must show the
//! parallax the heights predict.

use inspecsub_sim::camera::{RenderConfig, Renderer, VehiclePose, project};
use inspecsub_sim::world::{AlbedoRaster, HeightRaster, Seabed};
use nalgebra::{Matrix3, Vector3};
use types::CameraModel;

/// The downward camera at a quarter of its resolution (same field of view and distortion).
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

/// An albedo raster of `f(north, east)` over a square of side `size_m` centred on the origin.
fn raster(size_m: f64, mpp: f64, f: impl Fn(f64, f64) -> f64) -> AlbedoRaster {
    let n = (size_m / mpp).round() as usize + 1;
    let (north_m, east_m) = (size_m / 2.0, -size_m / 2.0);
    let mut data = Vec::with_capacity(n * n);
    for r in 0..n {
        for c in 0..n {
            data.push(f(north_m - r as f64 * mpp, east_m + c as f64 * mpp) as f32);
        }
    }
    AlbedoRaster {
        width: n,
        height: n,
        data,
        metres_per_pixel: mpp,
        north_m,
        east_m,
    }
}

/// Intensity-weighted centroid of the pixels brighter than `threshold` within `radius` px of `near`.
fn centroid(img: &image::GrayImage, threshold: u8, near: (f64, f64), radius: f64) -> (f64, f64) {
    let (mut s, mut su, mut sv) = (0.0, 0.0, 0.0);
    for (u, v, p) in img.enumerate_pixels() {
        let (du, dv) = (u as f64 - near.0, v as f64 - near.1);
        if p.0[0] > threshold && du.hypot(dv) < radius {
            let w = (p.0[0] - threshold) as f64;
            s += w;
            su += w * u as f64;
            sv += w * v as f64;
        }
    }
    assert!(s > 0.0, "nothing bright near {near:?}");
    (su / s, sv / s)
}

/// Rotation {V} → {W} written out as the product of elementary rotations, independently of the crate.
fn r_wv(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    let rx = Matrix3::new(
        1.0,
        0.0,
        0.0,
        0.0,
        roll.cos(),
        -roll.sin(),
        0.0,
        roll.sin(),
        roll.cos(),
    );
    let ry = Matrix3::new(
        pitch.cos(),
        0.0,
        pitch.sin(),
        0.0,
        1.0,
        0.0,
        -pitch.sin(),
        0.0,
        pitch.cos(),
    );
    let rz = Matrix3::new(
        yaw.cos(),
        -yaw.sin(),
        0.0,
        yaw.sin(),
        yaw.cos(),
        0.0,
        0.0,
        0.0,
        1.0,
    );
    rz * ry * rx
}

#[test]
fn a_flat_bottom_renders_as_the_analytic_plane_mapping_of_its_texture() {
    let texture = |x: f64, y: f64| {
        0.5 + 0.3 * (std::f64::consts::TAU * x / 0.15).sin() * (std::f64::consts::TAU * y / 0.2).cos()
    };
    let depth = 10.0;
    let seabed = Seabed::from_rasters(raster(3.0, 0.002, texture), None, depth).unwrap();
    let cam = small_camera();
    let r = Renderer::new(&cam, &RenderConfig::default()).unwrap();
    let pose = VehiclePose {
        x: 0.1,
        y: -0.05,
        z: 8.9,
        roll: 0.06,
        pitch: -0.08,
        yaw: 0.9,
    };
    let img = r.render_albedo(&seabed, &pose);

    // Independent mapping: pixel → normalised ray (types' inverse distortion) → camera axes in {V}
    // (u = starboard, v = aft, optical axis = down) → {W} → intersection with z = depth.
    let rot = r_wv(pose.roll, pose.pitch, pose.yaw);
    let centre = Vector3::new(pose.x, pose.y, pose.z) + rot * Vector3::from(cam.offset_m);
    let (mut sum, mut n) = (0.0, 0.0);
    for v in 0..cam.height {
        for u in 0..cam.width {
            let (xn, yn) = cam.unproject_normalised(u as f64, v as f64);
            let d = rot * Vector3::new(-yn, xn, 1.0);
            let t = (depth - centre.z) / d.z;
            let p = centre + d * t;
            let expect = (255.0 * texture(p.x, p.y)).round();
            let e = img.get_pixel(u, v).0[0] as f64 - expect;
            sum += e.abs();
            n += 1.0;
        }
    }
    let mad = sum / n;
    assert!(mad < 2.0, "mean abs difference {mad:.2} grey levels");
}

#[test]
fn a_bright_disk_lands_where_the_camera_model_projects_it() {
    let (dn, de, radius) = (0.25, -0.15, 0.02);
    let disk = move |x: f64, y: f64| if (x - dn).hypot(y - de) < radius { 0.9 } else { 0.2 };
    let depth = 12.0;
    let seabed = Seabed::from_rasters(raster(3.0, 0.001, disk), None, depth).unwrap();
    let cam = small_camera();
    let r = Renderer::new(&cam, &RenderConfig::default()).unwrap();
    for pose in [
        VehiclePose {
            x: 0.0,
            y: 0.0,
            z: 11.0,
            roll: 0.0,
            pitch: 0.0,
            yaw: 0.0,
        },
        VehiclePose {
            x: 0.05,
            y: 0.1,
            z: 10.9,
            roll: -0.07,
            pitch: 0.05,
            yaw: -2.1,
        },
    ] {
        let img = r.render_albedo(&seabed, &pose);
        let (pu, pv) = project(&cam, &pose, &Vector3::new(dn, de, depth)).unwrap();
        let (cu, cv) = centroid(&img, 60, (pu, pv), 15.0);
        let err = (cu - pu).hypot(cv - pv);
        assert!(
            err < 0.5,
            "pose {pose:?}: centroid ({cu:.2}, {cv:.2}) vs projection ({pu:.2}, {pv:.2})"
        );
    }
}

#[test]
fn picture_up_is_the_bow_and_right_is_starboard() {
    // A disk 0.2 m ahead of a north-facing vehicle is above the image centre; one to the east is right.
    let seabed = Seabed::from_rasters(
        raster(2.0, 0.002, |x, y| {
            if x.hypot(y - 0.2).min((x - 0.2).hypot(y)) < 0.02 {
                0.9
            } else {
                0.2
            }
        }),
        None,
        10.0,
    )
    .unwrap();
    let cam = small_camera();
    let r = Renderer::new(&cam, &RenderConfig::default()).unwrap();
    let img = r.render_albedo(&seabed, &VehiclePose::level(0.0, 0.0, 9.0, 0.0));
    let ahead = centroid(&img, 60, (95.5, 71.5 - 0.2 / 0.75 * cam.fy), 12.0);
    let right = centroid(&img, 60, (95.5 + 0.2 / 0.75 * cam.fx, 71.5), 12.0);
    assert!((ahead.0 - 95.5).abs() < 1.0 && ahead.1 < 50.0, "{ahead:?}");
    assert!((right.1 - 71.5).abs() < 1.0 && right.0 > 120.0, "{right:?}");
}

#[test]
fn a_boulder_shows_the_parallax_its_height_predicts() {
    // Flat bottom at 10 m with a flat-topped rock 0.3 m tall (radius 0.12 m, 3 cm soft edge) at the
    // origin; a bright disk on the rock's top and another on the bottom beside it.
    let (depth, tall) = (10.0, 0.3);
    let mpp = 0.005;
    let n = (2.0 / mpp) as usize + 1;
    let mut d = Vec::with_capacity(n * n);
    for r in 0..n {
        for c in 0..n {
            let (x, y) = (1.0 - r as f64 * mpp, -1.0 + c as f64 * mpp);
            let t = ((0.15 - x.hypot(y)) / 0.03).clamp(0.0, 1.0);
            d.push((depth - tall * t * t * (3.0 - 2.0 * t)) as f32);
        }
    }
    let heights = HeightRaster {
        width: n,
        height: n,
        depth_m: d,
        metres_per_pixel: mpp,
        north_m: 1.0,
        east_m: -1.0,
    };
    let ground = (0.0, 0.3);
    let albedo = raster(2.0, 0.001, |x, y| {
        if x.hypot(y) < 0.02 || (x - ground.0).hypot(y - ground.1) < 0.02 {
            0.9
        } else {
            0.2
        }
    });
    let seabed = Seabed::from_rasters(albedo, Some(heights), depth).unwrap();
    let cam = small_camera();
    let r = Renderer::new(&cam, &RenderConfig::default()).unwrap();
    let top = Vector3::new(0.0, 0.0, depth - tall);
    let bottom = Vector3::new(ground.0, ground.1, depth);
    // Two views 0.2 m apart along east, 1.2 m above the bottom.
    let views = [
        VehiclePose::level(-0.05, 0.05, 8.55, 0.0),
        VehiclePose::level(-0.05, 0.25, 8.55, 0.0),
    ];
    let mut shifts = Vec::new();
    for (name, p) in [("top", top), ("ground", bottom)] {
        let mut seen = Vec::new();
        for pose in &views {
            let pred = project(&cam, pose, &p).unwrap();
            let c = centroid(&r.render_albedo(&seabed, pose), 60, pred, 10.0);
            assert!(
                (c.0 - pred.0).hypot(c.1 - pred.1) < 0.5,
                "{name} at {pose:?}: {c:?} vs {pred:?}"
            );
            seen.push(c);
        }
        shifts.push(seen[0].0 - seen[1].0);
    }
    // Image shift = f·baseline/range: the rock's top, 0.3 m nearer, moves 1.4× as far as the bottom.
    let f = cam.fx;
    let range_top = depth - tall - (8.55 + cam.offset_m[2]);
    let range_bottom = depth - (8.55 + cam.offset_m[2]);
    assert!(
        (shifts[0] - f * 0.2 / range_top).abs() < 0.7,
        "top shift {}",
        shifts[0]
    );
    assert!(
        (shifts[1] - f * 0.2 / range_bottom).abs() < 0.7,
        "bottom shift {}",
        shifts[1]
    );
    assert!(shifts[0] - shifts[1] > 8.0, "parallax {shifts:?}");
}
