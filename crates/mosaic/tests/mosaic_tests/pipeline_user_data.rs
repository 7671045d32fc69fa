//! The whole pipeline on a user's own data (`images.csv`, a geodetic `nav.csv`, `camera.toml`): a
//! GeoTIFF in the right UTM zone that holds the cameras' nadir points.

use inspecsub_mosaic as mosaic;
use std::path::{Path, PathBuf};
use types::{CameraModel, Geodetic};

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Smooth multi-octave value noise in [0, 1] at (north, east) metres: a bottom with texture at every
/// scale, so that features can be found.
pub(crate) fn bottom(n: f64, e: f64) -> f64 {
    let hash = |i: i64, j: i64, k: u64| (testkit::lattice_hash(i, j, k) % 10_000) as f64 / 10_000.0;
    let mut v = 0.0;
    let mut amp = 0.5;
    for (k, cell) in [0.2f64, 0.08, 0.03, 0.012].iter().enumerate() {
        let (x, y) = (n / cell, e / cell);
        let (i, j) = (x.floor(), y.floor());
        let (fx, fy) = (x - i, y - j);
        let s = |t: f64| t * t * (3.0 - 2.0 * t);
        let (sx, sy) = (s(fx), s(fy));
        let (i, j) = (i as i64, j as i64);
        let a = hash(i, j, k as u64) * (1.0 - sy) + hash(i, j + 1, k as u64) * sy;
        let b = hash(i + 1, j, k as u64) * (1.0 - sy) + hash(i + 1, j + 1, k as u64) * sy;
        v += amp * (a * (1.0 - sx) + b * sx);
        amp *= 0.6;
    }
    v / 1.2
}

#[test]
fn user_data_end_to_end_gives_a_geotiff_in_the_right_utm_zone() {
    let dir = std::env::temp_dir().join(format!("inspecsub-mosaic-e2e-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("img")).unwrap();
    let cam = CameraModel {
        width: 320,
        height: 240,
        fx: 300.0,
        fy: 300.0,
        cx: 159.5,
        cy: 119.5,
        k1: 0.0,
        k2: 0.0,
        offset_m: [0.0; 3],
        ..Default::default()
    };
    write(
        &dir,
        "camera.toml",
        "width = 320\nheight = 240\nfx = 300\nfy = 300\ncx = 159.5\ncy = 119.5\n",
    );
    let origin = Geodetic {
        latitude_deg: 41.4,
        longitude_deg: 0.35,
        height_m: 0.0,
    };
    let frame = geo::LocalFrame::new(origin);
    let alt = 1.5;
    let mut nav = String::from("time,latitude,longitude,depth,altitude,yaw\n");
    let mut imgs = String::from("time,file\n");
    for i in 0..6 {
        let (n0, e0) = (0.02 * (i % 2) as f64, 0.35 * i as f64);
        let g = frame.to_geodetic([n0, e0, 0.0]);
        nav.push_str(&format!(
            "{},{:.10},{:.10},25,{alt},0\n",
            i as f64, g.latitude_deg, g.longitude_deg
        ));
        let img = image::GrayImage::from_fn(cam.width, cam.height, |u, v| {
            let (xn, yn) = ((u as f64 - cam.cx) / cam.fx, (v as f64 - cam.cy) / cam.fy);
            let light = 1.0 - 0.3 * (xn * xn + yn * yn);
            image::Luma([(40.0 + 200.0 * bottom(n0 - yn * alt, e0 + xn * alt) * light) as u8])
        });
        img.save(dir.join(format!("img/{i}.png"))).unwrap();
        imgs.push_str(&format!("{}.0,img/{i}.png\n", i));
    }
    let nav_p = write(&dir, "nav.csv", &nav);
    let imgs_p = write(&dir, "images.csv", &imgs);
    let out = dir.join("out/mosaic.tif");
    let inputs = mosaic::inputs::user_inputs(
        &imgs_p,
        &nav_p,
        mosaic::inputs::CameraSource::File(&dir.join("camera.toml")),
    )
    .unwrap();
    let mut config = mosaic::pipeline::MosaicConfig::default();
    config.grid.resolution_m = Some(0.01);
    config.grid.max_megapixels = 100;
    let products = mosaic::pipeline::run(&inputs, &config, &out, &mut mosaic::pipeline::Quiet).unwrap();
    assert_eq!(products.tif, out);
    assert!(out.with_extension("png").is_file() && out.with_extension("json").is_file());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap()).unwrap();
    assert_eq!(report["grid"]["epsg"], 32631);
    assert_eq!(report["images"].as_array().unwrap().len(), 6);
    // The mosaic's UTM extent holds the first camera's nadir point.
    let u = geo::to_utm(&origin).unwrap();
    let (e0, n0) = (
        report["grid"]["origin_easting_m"].as_f64().unwrap(),
        report["grid"]["origin_northing_m"].as_f64().unwrap(),
    );
    let w = report["grid"]["grid"]["width"].as_f64().unwrap() * 0.01;
    let h = report["grid"]["grid"]["height"].as_f64().unwrap() * 0.01;
    assert!(
        u.easting_m > e0 && u.easting_m < e0 + w && u.northing_m < n0 && u.northing_m > n0 - h,
        "{report}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
