//! The mosaic's GIS layers (issue 25) as GDAL/OGR read them: `STEM-dsm.tif` a Float32 COG of depth in the
//! mosaic's CRS on the mosaic's grid family, its depths those of the simulator's true bottom where the
//! relief was measured and nodata elsewhere; `STEM-footprints.geojson` WGS 84 polygons with their
//! properties; `STEM-ties.ply` the tie points in UTM doubles. Without `gdalinfo`/`ogrinfo` the GDAL part
//! is skipped with a notice, except under CI (`CI=true`), where that is a failure.
//!
//! The height map is gridded as the pipeline grids the bundle adjustment's tie points
//! ([`HeightMap::from_points`]), from points on the simulator's Mequinenza relief over part of the
//! mosaic only, so the DSM has both measured cells and cells it must leave without data.

use inspecsub_mosaic as mosaic;
use mosaic::bundle::TiePoint;
use mosaic::output::{LayerInputs, NODATA, OutputConfig, plan_grid, write_layers};
use mosaic::relief::{HeightMap, HeightMapConfig};
use rand::{RngExt, SeedableRng};
use sim::world::{Area, Seabed, SeabedConfig};
use std::process::Command;
use types::{CameraModel, Geodetic};

/// Three images in a row, 1 mm per pixel, north along −v, 0.4 m apart eastwards.
fn placements(camera: &CameraModel) -> Vec<mosaic::ImagePlacement> {
    let s = 0.001;
    (0..3)
        .map(|i| {
            let east = 0.4 * i as f64;
            mosaic::ImagePlacement {
                file: format!("images/{i:06}.png").into(),
                time: 10.0 + 0.5 * i as f64,
                image_to_world: nalgebra::Matrix3::new(
                    0.0,
                    -s,
                    s * camera.cy,
                    s,
                    0.0,
                    east - s * camera.cx,
                    0.0,
                    0.0,
                    1.0,
                ),
                camera: None,
            }
        })
        .collect()
}

fn gdal_json(tool: &str, args: &[&str], path: &std::path::Path) -> serde_json::Value {
    let out = Command::new(tool).args(args).arg(path).output().unwrap();
    assert!(
        out.status.success(),
        "{tool}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("ERROR") && !stderr.contains("Warning"),
        "{tool} complained: {stderr}"
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn the_dsm_footprints_and_tie_points_are_read_by_gdal_on_the_mosaics_map() {
    let dir = std::env::temp_dir().join(format!("mosaic-gis-layers-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let tif = dir.join("mosaic.tif");
    let frame = geo::LocalFrame::new(Geodetic {
        latitude_deg: 41.37,
        longitude_deg: 0.3,
        height_m: 171.0,
    });
    // Without distortion, so that the footprint's first vertex is the image's corner pixel exactly.
    let camera = CameraModel {
        k1: 0.0,
        k2: 0.0,
        ..CameraModel::ictineu_downward()
    };
    let placements = placements(&camera);
    let grid = plan_grid(&placements, &camera, &frame, Some(0.001), 1 << 30).unwrap();
    let seabed = Seabed::generate(
        &SeabedConfig {
            area: Area::centred(0.0, 0.4, 2.0, 2.5),
            ..SeabedConfig::mequinenza()
        },
        3,
    )
    .unwrap();
    // Tie points on the true bottom, 1 mm noise, under the first image only.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (n_half, e_max) = (0.5 * f64::from(camera.height) * 0.001, 0.4);
    let ties: Vec<TiePoint> = (0..6000)
        .map(|_| {
            let n = rng.random_range(-n_half..n_half);
            let e = rng.random_range(-e_max..e_max);
            let noise: f64 = rng.random_range(-0.001..0.001);
            TiePoint {
                position: [n, e, seabed.height_at(n, e) + noise],
                views: 3,
                rms_px: 0.4,
            }
        })
        .collect();
    let pts: Vec<[f64; 3]> = ties.iter().map(|t| t.position).collect();
    let (map, _) = HeightMap::from_points(&pts, &HeightMapConfig::default()).unwrap();
    let registration = mosaic::Registration {
        placements: placements.clone(),
        pairs: Vec::new(),
        skipped: Vec::new(),
        stats: mosaic::register::RegistrationStats {
            loop_iterations: 0,
            pairs_tried: 0,
            rms_px: 0.0,
            max_px: 0.0,
            prior_rms: 0.0,
            unconstrained: Vec::new(),
            bundle: None,
        },
        tie_points: ties.clone(),
        camera: None,
    };
    let layers = write_layers(
        &LayerInputs {
            registration: &registration,
            drawn: &placements[..2],
            relief: Some(&map),
            camera: &camera,
            grid: &grid,
            output: &OutputConfig::default(),
        },
        &tif,
    )
    .unwrap();
    let dsm = layers.dsm.clone().expect("a DSM with relief");
    assert_eq!(dsm.path, dir.join("mosaic-dsm.tif"));
    assert_eq!(layers.footprints, dir.join("mosaic-footprints.geojson"));
    assert_eq!(
        layers.ties_ply.as_deref(),
        Some(dir.join("mosaic-ties.ply").as_path())
    );
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.iter().all(|n| !n.starts_with('.')),
        "a temporary file is left: {names:?}"
    );

    // The PLY: header, then x, y, z doubles, views, rms_px; the points where the exact conversion puts them.
    let bytes = std::fs::read(layers.ties_ply.as_ref().unwrap()).unwrap();
    let end = bytes.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    let header = std::str::from_utf8(&bytes[..end]).unwrap();
    assert!(
        header.starts_with("ply\nformat binary_little_endian 1.0\n"),
        "{header}"
    );
    assert!(
        header.contains(&format!("comment crs EPSG:{}", grid.epsg)),
        "{header}"
    );
    assert!(
        header.contains(&format!("element vertex {}\n", ties.len())),
        "{header}"
    );
    let record = 3 * 8 + 4 + 4;
    assert_eq!(bytes.len() - end, ties.len() * record);
    for (k, t) in ties.iter().enumerate().step_by(97) {
        let r = &bytes[end + k * record..end + (k + 1) * record];
        let f = |i: usize| f64::from_le_bytes(r[8 * i..8 * i + 8].try_into().unwrap());
        let u = geo::to_utm_zone(
            &frame.to_geodetic([t.position[0], t.position[1], 0.0]),
            grid.zone,
            grid.north,
        )
        .unwrap();
        assert!(
            (f(0) - u.easting_m).abs() < 1e-3 && (f(1) - u.northing_m).abs() < 1e-3,
            "point {k}"
        );
        assert_eq!(f(2), -t.position[2]);
        assert_eq!(u32::from_le_bytes(r[24..28].try_into().unwrap()), 3);
    }

    if !testkit::gdal::available_with_ogr() {
        return;
    }
    // The DSM: Float32, nodata, depth in metres, the mosaic's CRS, origin and a whole number of its pixels.
    let info = gdal_json("gdalinfo", &["-json"], &dsm.path);
    let wkt = info["coordinateSystem"]["wkt"].as_str().unwrap();
    assert!(wkt.contains(&format!("ID[\"EPSG\",{}]", grid.epsg)), "{wkt}");
    assert_eq!(info["metadata"]["IMAGE_STRUCTURE"]["LAYOUT"], "COG");
    let band = &info["bands"][0];
    assert_eq!(band["type"], "Float32");
    assert_eq!(band["noDataValue"].as_f64(), Some(f64::from(NODATA)));
    assert_eq!(band["unit"], "m");
    let g = testkit::gdal::geo_transform(&info);
    assert!((g[0] - grid.origin_easting_m).abs() < 1e-9 && (g[3] - grid.origin_northing_m).abs() < 1e-9);
    let k = g[1] / grid.pixel_size_m;
    assert!((k - k.round()).abs() < 1e-9 && k.round() as u32 == dsm.cell_px && (g[5] + g[1]).abs() < 1e-12);
    assert!(
        (g[1] - HeightMapConfig::default().cell_m).abs() <= 0.5 * grid.pixel_size_m,
        "{g:?}"
    );

    // The depths as GDAL decodes them, against the true bottom at each cell's centre (exact UTM → {W}).
    let values = testkit::gdal::f32_band(&dsm.path, &dir.join("dsm.raw"));
    let (cols, rows) = (dsm.size.0 as usize, dsm.size.1 as usize);
    assert_eq!(values.len(), cols * rows);
    let (mut sq, mut n, mut nodata_east, mut data_east) = (0.0, 0usize, 0usize, 0usize);
    for r in 0..rows {
        for c in 0..cols {
            let (e, nn) = (g[0] + (c as f64 + 0.5) * g[1], g[3] + (r as f64 + 0.5) * g[5]);
            let geod = geo::from_utm(&geo::Utm {
                zone: grid.zone,
                north: grid.north,
                easting_m: e,
                northing_m: nn,
            })
            .unwrap();
            let w = frame.to_ned(&Geodetic {
                height_m: frame.origin().height_m,
                ..geod
            });
            let v = values[r * cols + c];
            // Well east of the tie points: no measured relief.
            if w[1] > e_max + 0.1 {
                if v == NODATA {
                    nodata_east += 1;
                } else {
                    data_east += 1;
                }
                continue;
            }
            if v != NODATA && w[0].abs() < n_half - 0.05 && w[1].abs() < e_max - 0.05 {
                sq += (f64::from(v) - seabed.height_at(w[0], w[1])).powi(2);
                n += 1;
            }
        }
    }
    let rms = (sq / n.max(1) as f64).sqrt();
    eprintln!(
        "DSM: {n} cells inside the tie points, RMS {:.2} mm from the true bottom; east of them {nodata_east} nodata, {data_east} with data",
        rms * 1e3
    );
    assert!(n > 500, "only {n} cells with depth inside the tie points");
    assert!(rms < 0.004, "DSM RMS {rms} m from the true bottom");
    assert!(
        nodata_east > 100 && data_east == 0,
        "{data_east} cells with data beyond the measured relief"
    );

    // The footprints: WGS 84 polygons, one per placement, with time and quality.
    let text = testkit::gdal::ogr_summary(&layers.footprints);
    assert!(text.contains("Geometry: Polygon"), "{text}");
    assert!(text.contains("Feature Count: 3"), "{text}");
    assert!(testkit::gdal::is_wgs84(&text), "{text}");
    for field in [
        "time_s: Real",
        "drawn: Integer(Boolean)",
        "on_measured_relief: Real",
        "file: String",
    ] {
        assert!(text.contains(field), "no {field} in {text}");
    }
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&layers.footprints).unwrap()).unwrap();
    let f = doc["features"].as_array().unwrap();
    let drawn: Vec<bool> = f
        .iter()
        .map(|x| x["properties"]["drawn"].as_bool().unwrap())
        .collect();
    assert_eq!(drawn, [true, true, false]);
    let measured: Vec<f64> = f
        .iter()
        .map(|x| x["properties"]["on_measured_relief"].as_f64().unwrap())
        .collect();
    // The first image lies over the tie points; the last mostly east of them.
    assert!(measured[0] > 0.9 && measured[2] < 0.6, "{measured:?}");
    // The first footprint's corners against the exact geodetic position of the image's corners.
    let ring = f[0]["geometry"]["coordinates"][0].as_array().unwrap();
    assert_eq!(ring.first(), ring.last());
    let corner = frame.to_geodetic([0.001 * camera.cy, -0.001 * camera.cx, 0.0]);
    let closest = ring
        .iter()
        .map(|p| {
            let (lon, lat) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
            (lon - corner.longitude_deg).hypot(lat - corner.latitude_deg)
        })
        .fold(f64::INFINITY, f64::min);
    assert!(
        closest < 2e-8,
        "no footprint vertex at the image's top-left corner ({closest}°)"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
