//! The mosaic count's GIS layers (issue 25): a target's easting and northing fall on its shell in
//! `mosaic.tif` and on the simulator's true shell; `targets.csv`'s and `density.csv`'s map columns agree
//! with an independent geodetic conversion of their {W} columns; GDAL/OGR read `targets.geojson` as
//! WGS 84 points and `density.tif` as a Float32 COG in the mosaic's CRS whose cells hold the targets per
//! m² of counted bottom.
//!
//! The dive is the simulator's Mequinenza bottom (relief, texture, mussel colonies) drawn as its truth
//! orthophoto (`round(255 · albedo)`, what `truth/orthophoto_utm.tif` holds) onto a mosaic grid planned
//! as the pipeline plans one, in the UTM zone of a dive off Mequinenza: the geometry of the chain from
//! the mosaic on, without the cost of flying and registering a dive. Without `gdalinfo`/`ogrinfo` the
//! GDAL part is skipped with a notice, except under CI (`CI=true`), where that is a failure.

use dive_io::DiveFolder;
use dive_io::folder::TruthTargetRow;
use inspecsub_targets::TargetConfig;
use inspecsub_targets::mosaic_count::run_targets;
use mosaic::output::{GeoGrid, MosaicReport, plan_grid};
use sim::world::{Area, Mussel, Seabed, SeabedConfig};
use std::path::Path;
use std::process::Command;
use types::{CameraModel, Geodetic};

/// Mosaic pixel, m.
const MPP: f64 = 0.001;
/// Side of the mosaicked square, m.
const SIDE_M: f64 = 1.4;

fn origin() -> Geodetic {
    Geodetic {
        latitude_deg: 41.37,
        longitude_deg: 0.3,
        height_m: 171.0,
    }
}

/// The grid the pipeline would plan for one image covering the square centred on (north, east).
fn grid_over(frame: &geo::LocalFrame, north: f64, east: f64) -> GeoGrid {
    let camera = CameraModel::ictineu_downward();
    let s = SIDE_M / f64::from(camera.width.max(camera.height));
    // North along −v, east along u, the principal point at (north, east).
    let h = nalgebra::Matrix3::new(
        0.0,
        -s,
        north + s * camera.cy,
        s,
        0.0,
        east - s * camera.cx,
        0.0,
        0.0,
        1.0,
    );
    let placement = mosaic::ImagePlacement {
        file: "images/000000.png".into(),
        time: 0.0,
        image_to_world: h,
        camera: None,
    };
    plan_grid(&[placement], &camera, frame, Some(MPP), 1 << 30).unwrap()
}

/// Draws the bottom's albedo onto `grid` and writes `mosaic.tif` + `mosaic.json` into `dive`.
fn write_mosaic(dive: &Path, seabed: &Seabed, grid: &GeoGrid) {
    let (w, h) = (grid.grid.width, grid.grid.height);
    let mut gray = vec![0u8; w * h];
    let alpha = vec![255u8; w * h];
    for r in 0..h {
        for c in 0..w {
            let (n, e) = grid.grid.world(c as f64, r as f64);
            gray[r * w + c] = (255.0 * seabed.albedo_filtered(n, e, MPP))
                .round()
                .clamp(0.0, 255.0) as u8;
        }
    }
    let folder = DiveFolder::new(dive);
    let spec = mosaic::geotiff::GeoTiffSpec {
        width: w as u32,
        height: h as u32,
        epsg: grid.epsg,
        origin_easting_m: grid.origin_easting_m,
        origin_northing_m: grid.origin_northing_m,
        pixel_size_m: grid.pixel_size_m,
        tile_px: 256,
        deflate_level: 5,
    };
    let mut cog = mosaic::geotiff::CogWriter::create(&folder.mosaic_tif(), spec).unwrap();
    cog.write_rows(&gray, &alpha, h).unwrap();
    cog.finish().unwrap();
    let report = MosaicReport {
        geotiff: "mosaic.tif".into(),
        preview: "mosaic.png".into(),
        grid: grid.clone(),
        images: Vec::new(),
        registration: None,
        blend: mosaic::blend::BlendStats {
            width: w,
            height: h,
            coarse_factor: 1,
            tiles: 1,
            covered_px: w * h,
            max_solver_cycles: 0,
            worst_residual: 0.0,
            tone_range: (0.0, 255.0),
            images_used: 1,
            images_skipped: Vec::new(),
            flat_field_images: 0,
            colour: None,
        },
        relief_quality: None,
        seams: None,
    };
    dive_io::folder::write_json_pretty(&folder.mosaic_json(), &report).unwrap();
}

/// Mean grey level of the mosaic within `r0..r1` pixels of (col, row).
fn ring_mean(gray: &[f32], w: usize, h: usize, (c, r): (f64, f64), r0: f64, r1: f64) -> f64 {
    let (mut s, mut n) = (0.0, 0);
    let k = r1.ceil() as i64;
    for dy in -k..=k {
        for dx in -k..=k {
            let d = ((dx * dx + dy * dy) as f64).sqrt();
            let (x, y) = (c.round() as i64 + dx, r.round() as i64 + dy);
            if d >= r0 && d <= r1 && x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                s += f64::from(gray[y as usize * w + x as usize]);
                n += 1;
            }
        }
    }
    s / f64::from(n.max(1))
}

#[test]
fn targets_on_the_map_fall_on_their_shells_and_gdal_reads_the_layers() {
    let dir = std::env::temp_dir().join(format!("targets-gis-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let frame = geo::LocalFrame::new(origin());
    let cfg = SeabedConfig {
        area: Area::centred(0.0, 0.0, 8.0, 8.0),
        ..SeabedConfig::mequinenza()
    };
    let seabed = Seabed::generate(&cfg, 7).unwrap();
    // The square about the colony with the most shells within it.
    let inside = |c: [f64; 2], m: &sim::world::Mussel| {
        (m.x - c[0]).abs() < 0.45 * SIDE_M && (m.y - c[1]).abs() < 0.45 * SIDE_M
    };
    let centre = seabed
        .mussels()
        .iter()
        .filter(|m| m.x.abs() < 3.0 && m.y.abs() < 3.0)
        .map(|m| [m.x, m.y])
        .max_by_key(|c| seabed.mussels().iter().filter(|m| inside(*c, m)).count())
        .unwrap();
    let grid = grid_over(&frame, centre[0], centre[1]);
    write_mosaic(&dir, &seabed, &grid);
    let folder = DiveFolder::new(&dir);
    let truth: Vec<TruthTargetRow> = seabed.mussels().iter().map(Mussel::truth_row).collect();
    folder.write_truth_targets(&truth).unwrap();

    let outcome = run_targets(&dir, &TargetConfig::default()).unwrap();
    let rows = folder.read_targets().unwrap();
    assert_eq!(rows.len(), outcome.found.len());
    let in_square = seabed.mussels().iter().filter(|m| inside(centre, m)).count();
    assert!(
        rows.len() >= 10,
        "{} targets found ({in_square} true shells in the square)",
        rows.len()
    );

    // The map columns against an independent conversion: {W} → geodetic → UTM of the grid's zone.
    let exact = |x: f64, y: f64| {
        let g = frame.to_geodetic([x, y, 0.0]);
        (g, geo::to_utm_zone(&g, grid.zone, grid.north).unwrap())
    };
    for t in &rows {
        let (g, u) = exact(t.x, t.y);
        assert_eq!(t.epsg, grid.epsg);
        assert!(
            (t.easting_m - u.easting_m).abs() < 1e-3 && (t.northing_m - u.northing_m).abs() < 1e-3,
            "target at {:.4}, {:.4}: UTM {:.4}, {:.4} vs exact {:.4}, {:.4}",
            t.x,
            t.y,
            t.easting_m,
            t.northing_m,
            u.easting_m,
            u.northing_m
        );
        assert!((t.latitude_deg - g.latitude_deg).abs() < 2e-8, "{t:?}");
        assert!((t.longitude_deg - g.longitude_deg).abs() < 2e-8, "{t:?}");
    }
    for d in folder.read_density().unwrap() {
        let (g, u) = exact(d.x, d.y);
        assert!((d.easting_m - u.easting_m).abs() < 2e-3 && (d.northing_m - u.northing_m).abs() < 2e-3);
        assert!(
            (d.latitude_deg - g.latitude_deg).abs() < 5e-8
                && (d.longitude_deg - g.longitude_deg).abs() < 5e-8
        );
    }

    // Each target's easting/northing, through mosaic.tif's own geotransform, is on a dark shell: its
    // centre darker than the bottom around it, and a true shell within the shell's radius.
    let tif = geo::geotiff::read(&folder.mosaic_tif()).unwrap();
    let gt = tif.georef.transform.0;
    let (w, h) = (tif.width, tif.height);
    let gray: Vec<f32> = match &tif.samples {
        geo::geotiff::Samples::U8(v) => v.chunks_exact(2).map(|p| f32::from(p[0])).collect(),
        geo::geotiff::Samples::U16(_) => panic!("mosaic.tif: 16-bit samples"),
    };
    assert!(gt[2] == 0.0 && gt[4] == 0.0, "mosaic.tif is north-up: {gt:?}");
    let truth_utm: Vec<(f64, f64, f64)> = truth
        .iter()
        .map(|t| {
            let u = exact(t.x, t.y).1;
            (u.easting_m, u.northing_m, t.diameter_m)
        })
        .collect();
    let (mut on_shell, mut on_truth) = (0, 0);
    // Offsets (east, north) of the targets on a true shell from that shell, m.
    let mut offsets = Vec::new();
    for t in &rows {
        // GDAL's geotransform names pixel corners; pixel (c, r)'s centre is at c + ½, r + ½.
        let (c, r) = (
            (t.easting_m - gt[0]) / gt[1] - 0.5,
            (t.northing_m - gt[3]) / gt[5] - 0.5,
        );
        let radius_px = 0.5 * t.width_m / MPP;
        let core = ring_mean(&gray, w, h, (c, r), 0.0, (0.5 * radius_px).max(1.0));
        let ring = ring_mean(
            &gray,
            w,
            h,
            (c, r),
            0.5 * t.diameter_m / MPP + 2.0,
            0.5 * t.diameter_m / MPP + 5.0,
        );
        let dark = core < 0.85 * ring;
        let near = truth_utm
            .iter()
            .map(|&(e, n, d)| ((e - t.easting_m).hypot(n - t.northing_m), d, e, n))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap();
        let true_shell = near.0 < 0.5 * near.1.max(t.diameter_m);
        if true_shell {
            offsets.push((t.easting_m - near.2, t.northing_m - near.3));
        }
        on_truth += usize::from(true_shell);
        // A target on a true shell must find that shell in mosaic.tif where its map position says.
        on_shell += usize::from(dark && true_shell);
    }
    let n = rows.len();
    assert!(
        on_shell == on_truth,
        "{on_shell} of the {on_truth} targets on a true shell are on a dark shell in mosaic.tif"
    );
    // The detector's precision is not the question here (its own tests measure it); where the targets
    // on true shells lie is: on them, with no offset, to the detector's centring.
    assert!(
        on_truth >= 50 && 2 * on_truth >= n,
        "only {on_truth} of {n} targets within a shell's radius of a true shell"
    );
    let k = offsets.len() as f64;
    let bias = offsets
        .iter()
        .fold((0.0, 0.0), |a, o| (a.0 + o.0 / k, a.1 + o.1 / k));
    let rms = (offsets.iter().map(|o| o.0 * o.0 + o.1 * o.1).sum::<f64>() / k).sqrt();
    eprintln!(
        "{n} targets: {on_truth} on a true shell, all on the dark shell in mosaic.tif; their easting/northing \
         {:.2} mm RMS from the true shells', mean offset ({:.2}, {:.2}) mm",
        rms * 1e3,
        bias.0 * 1e3,
        bias.1 * 1e3
    );
    assert!(rms < 0.004, "targets {rms} m RMS from their true shells");
    assert!(
        bias.0.hypot(bias.1) < 0.001,
        "targets offset {bias:?} m from their true shells"
    );

    if !testkit::gdal::available_with_ogr() {
        return;
    }
    // targets.geojson: WGS 84 points, one per row of targets.csv, with its properties.
    let text = testkit::gdal::ogr_summary(&folder.targets_geojson());
    assert!(text.contains("Geometry: Point"), "{text}");
    assert!(text.contains(&format!("Feature Count: {n}")), "{text}");
    assert!(testkit::gdal::is_wgs84(&text), "{text}");
    for field in [
        "easting_m: Real",
        "northing_m: Real",
        "epsg: Integer",
        "diameter_m: Real",
        "snr: Real",
    ] {
        assert!(text.contains(field), "no {field} in {text}");
    }
    // The points' coordinates as OGR reads them.
    let out = Command::new("ogrinfo")
        .args(["-ro", "-al", "-q"])
        .arg(folder.targets_geojson())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let points: Vec<(f64, f64)> = text
        .lines()
        .filter_map(|l| l.trim().strip_prefix("POINT ("))
        .map(|p| {
            let v: Vec<f64> = p
                .trim_end_matches(')')
                .split(' ')
                .map(|s| s.parse().unwrap())
                .collect();
            (v[0], v[1])
        })
        .collect();
    assert_eq!(points.len(), n);
    for (p, t) in points.iter().zip(&rows) {
        assert!(
            (p.0 - t.longitude_deg).abs() < 2e-9 && (p.1 - t.latitude_deg).abs() < 2e-9,
            "{p:?} vs {t:?}"
        );
    }

    // density.tif: Float32 in the mosaic's CRS, on the mosaic's origin, whole cells of its pixels.
    let out = Command::new("gdalinfo")
        .arg("-json")
        .arg(folder.density_tif())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let wkt = info["coordinateSystem"]["wkt"].as_str().unwrap();
    assert!(wkt.contains(&format!("ID[\"EPSG\",{}]", grid.epsg)), "{wkt}");
    assert_eq!(info["metadata"]["IMAGE_STRUCTURE"]["LAYOUT"], "COG");
    let b = &info["bands"][0];
    assert_eq!(b["type"], "Float32");
    assert_eq!(b["noDataValue"].as_f64(), Some(f64::from(mosaic::output::NODATA)));
    let g = testkit::gdal::geo_transform(&info);
    assert!((g[0] - grid.origin_easting_m).abs() < 1e-9 && (g[3] - grid.origin_northing_m).abs() < 1e-9);
    let k = g[1] / grid.pixel_size_m;
    assert!(
        (k - k.round()).abs() < 1e-9 && (g[5] + g[1]).abs() < 1e-12,
        "{g:?}"
    );
    // Every cell the mosaic covers whole holds its targets per m².
    let values = testkit::gdal::f32_band(&folder.density_tif(), &dir.join("density.raw"));
    let cols = info["size"][0].as_u64().unwrap() as usize;
    let rows_n = info["size"][1].as_u64().unwrap() as usize;
    assert_eq!(values.len(), cols * rows_n);
    let kk = k.round() as usize;
    let mut checked = 0;
    for cr in 0..rows_n {
        for cc in 0..cols {
            if (cc + 1) * kk > w || (cr + 1) * kk > h {
                continue;
            }
            let (e0, n0) = (g[0] + cc as f64 * g[1], g[3] - cr as f64 * g[1]);
            let count = rows
                .iter()
                .filter(|t| {
                    t.easting_m >= e0
                        && t.easting_m < e0 + g[1]
                        && t.northing_m <= n0
                        && t.northing_m > n0 - g[1]
                })
                .count();
            let want = count as f64 / (g[1] * g[1]);
            let got = f64::from(values[cr * cols + cc]);
            assert!(
                (got - want).abs() < 1e-3 * want.max(1.0),
                "cell ({cc}, {cr}): {got} vs {want}"
            );
            checked += 1;
        }
    }
    assert!(checked >= 1, "no density cell inside the mosaic");
    let _ = std::fs::remove_dir_all(&dir);
}
