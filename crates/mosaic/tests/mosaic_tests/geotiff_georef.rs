//! The mosaic grid's georeference against exact conversions: every pixel centre mapped to {W} by the
//! grid must land, through geodetic coordinates, on its own UTM coordinates (north-up in the UTM grid,
//! not in {W}: at this site the meridian convergence is ~1.8°). Then the whole chain through GDAL.

use inspecsub_mosaic as mosaic;
use mosaic::ImagePlacement;
use mosaic::blend::{BlendConfig, MemoryImages};
use mosaic::output::{OutputConfig, ProductInputs, plan_grid, write_products};
use nalgebra::Matrix3;
use std::path::PathBuf;
use types::{CameraModel, Geodetic};

use crate::small_camera;

fn camera() -> CameraModel {
    small_camera::small_camera(0.0)
}

fn placement(cam: &CameraModel, north: f64, east: f64, alt: f64) -> Matrix3<f64> {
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
    Matrix3::new(1.0, 0.0, north, 0.0, 1.0, east, 0.0, 0.0, 1.0) * k
}

fn placements(spacing: f64) -> Vec<ImagePlacement> {
    let cam = camera();
    let mut v = Vec::new();
    for i in 0..3 {
        for j in 0..4 {
            let h = placement(&cam, 40.0 + i as f64 * spacing, -25.0 + j as f64 * spacing, 1.5);
            v.push(ImagePlacement {
                file: PathBuf::from(format!("{i}_{j}.png")),
                time: 0.0,
                image_to_world: h,
                camera: None,
            });
        }
    }
    v
}

fn check_grid(origin: Geodetic, epsg: u32) {
    let frame = geo::LocalFrame::new(origin);
    let p = placements(6.0);
    let g = plan_grid(&p, &camera(), &frame, Some(0.005), 1 << 32).unwrap();
    assert_eq!(g.epsg, epsg);
    assert!(
        g.affine_residual_m < 1e-4,
        "affine residual {} m",
        g.affine_residual_m
    );
    let res = g.pixel_size_m;
    for &(c, r) in &[
        (0.0, 0.0),
        (g.grid.width as f64 - 1.0, 0.0),
        (1234.0, 777.0),
        (0.0, g.grid.height as f64 - 1.0),
    ] {
        let (n, e) = g.grid.world(c, r);
        let u = geo::to_utm_zone(&frame.to_geodetic([n, e, 0.0]), g.zone, g.north).unwrap();
        let want_e = g.origin_easting_m + (c + 0.5) * res;
        let want_n = g.origin_northing_m - (r + 0.5) * res;
        assert!(
            (u.easting_m - want_e).abs() < 1e-3 && (u.northing_m - want_n).abs() < 1e-3,
            "pixel ({c}, {r}): UTM ({}, {}) vs grid ({want_e}, {want_n})",
            u.easting_m,
            u.northing_m
        );
    }
    // Every image centre falls inside the grid, at the pixel its UTM coordinates say.
    for pl in &p {
        let w = pl.image_to_world * nalgebra::Vector3::new(79.5, 59.5, 1.0);
        let u = geo::to_utm_zone(&frame.to_geodetic([w.x / w.z, w.y / w.z, 0.0]), g.zone, g.north).unwrap();
        let c = (u.easting_m - g.origin_easting_m) / res - 0.5;
        let r = (g.origin_northing_m - u.northing_m) / res - 0.5;
        assert!(c > 0.0 && r > 0.0 && c < g.grid.width as f64 && r < g.grid.height as f64);
        let (n, e) = g.grid.world(c, r);
        assert!(((n - w.x / w.z).powi(2) + (e - w.y / w.z).powi(2)).sqrt() < 1e-3);
    }
    // Origin snapped to whole pixels.
    assert!(((g.origin_easting_m / res).round() * res - g.origin_easting_m).abs() < 1e-6);
}

#[test]
fn grid_is_north_up_in_utm_to_a_millimetre_north_and_south() {
    // Far from the central meridian (3° E) of zone 31: convergence ≈ −1.75°.
    check_grid(
        Geodetic {
            latitude_deg: 41.4,
            longitude_deg: 0.35,
            height_m: 0.0,
        },
        32631,
    );
    check_grid(
        Geodetic {
            latitude_deg: -33.9,
            longitude_deg: 151.2,
            height_m: 0.0,
        },
        32756,
    );
}

#[test]
fn default_resolution_is_the_ground_sampling_distance() {
    let frame = geo::LocalFrame::new(Geodetic {
        latitude_deg: 41.4,
        longitude_deg: 0.35,
        height_m: 0.0,
    });
    let g = plan_grid(&placements(6.0), &camera(), &frame, None, 1 << 32).unwrap();
    assert!(
        (g.pixel_size_m - 0.01).abs() < 1e-9,
        "1.5 m / 150 px = 1 cm, got {}",
        g.pixel_size_m
    );
    assert!(
        plan_grid(&placements(6.0), &camera(), &frame, Some(1e-5), 1_000_000).is_err(),
        "pixel cap"
    );
    assert!(plan_grid(&placements(6.0), &camera(), &frame, Some(-1.0), 1 << 32).is_err());
}

#[test]
fn gdal_reads_the_products_georeference() {
    if !testkit::gdal::available() {
        return;
    }
    let frame = geo::LocalFrame::new(Geodetic {
        latitude_deg: 41.4,
        longitude_deg: 0.35,
        height_m: 0.0,
    });
    let p = placements(1.2);
    let cam = camera();
    let images = MemoryImages(
        (0..p.len())
            .map(|i| {
                image::GrayImage::from_fn(160, 120, |u, v| {
                    image::Luma([(60 + (u * 3 + v * 5 + i as u32 * 11) % 150) as u8])
                })
            })
            .collect(),
    );
    let g = plan_grid(&p, &cam, &frame, None, 1 << 32).unwrap();
    let dir = std::env::temp_dir().join(format!("inspecsub-georef-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tif = dir.join("mosaic.tif");
    let report = write_products(
        ProductInputs {
            placements: &p,
            registration: None,
            camera: &cam,
            source: &images,
            grid: &g,
            blend: &BlendConfig::default(),
            output: &OutputConfig::default(),
            relief: None,
        },
        &tif,
        &|_, _, _| {},
    )
    .unwrap();
    assert_eq!(report.blend.images_used, p.len());
    assert!(dir.join("mosaic.png").is_file() && dir.join("mosaic.json").is_file());
    let out = std::process::Command::new("gdalinfo")
        .arg("-json")
        .arg(&tif)
        .output()
        .unwrap();
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        info["coordinateSystem"]["wkt"]
            .as_str()
            .unwrap()
            .contains("ID[\"EPSG\",32631]")
    );
    let gt = testkit::gdal::geo_transform(&info);
    assert!(
        (gt[0] - g.origin_easting_m).abs() < 0.01 && (gt[3] - g.origin_northing_m).abs() < 0.01,
        "{gt:?}"
    );
    assert!(
        (gt[1] - g.pixel_size_m).abs() < 1e-12
            && (gt[5] + g.pixel_size_m).abs() < 1e-12
            && gt[2] == 0.0
            && gt[4] == 0.0
    );
    assert_eq!(info["size"], serde_json::json!([g.grid.width, g.grid.height]));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("mosaic.json")).unwrap()).unwrap();
    assert_eq!(json["images"].as_array().unwrap().len(), p.len());
    let _ = std::fs::remove_dir_all(&dir);
}
