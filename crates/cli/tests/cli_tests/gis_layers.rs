//! Issue 25's GIS layers on the whole chain: a simulated Mequinenza survey flown, navigated, mosaicked
//! and counted; GDAL/OGR read every layer in the right CRS, `mosaic-dsm.tif` is on the mosaic's grid
//! family, and its depths are the simulator's true bottom's within an RMS bound once the mosaic's
//! georeference offset (the acoustic navigation's, decimetres) is removed.
//!
//! Minutes of rendering and mosaicking, so ignored in the default suite; run it in release:
//! `cargo test --release -p inspecsub --test cli_tests gis_layers:: -- --ignored --nocapture`
//! (`GIS_DIVE_DURATION=S` for another survey length, default 40 s).

use std::path::Path;
use std::process::Command;

fn run(args: &[&str], dive: &Path) {
    let out = Command::new(env!("CARGO_BIN_EXE_inspecsub"))
        .args(args)
        .arg(dive)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "inspecsub {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn json(tool: &str, path: &Path) -> serde_json::Value {
    let out = Command::new(tool).arg("-json").arg(path).output().unwrap();
    assert!(
        out.status.success(),
        "{tool}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
#[ignore = "minutes of rendering and mosaicking: run it in release (see the module doc)"]
fn every_layer_of_a_flown_dive_is_read_by_gdal_and_the_dsm_is_the_true_bottom() {
    let duration = std::env::var("GIS_DIVE_DURATION").unwrap_or_else(|_| "40".into());
    let dive = std::env::temp_dir().join(format!("inspecsub-gis-layers-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dive);
    let out = Command::new(env!("CARGO_BIN_EXE_inspecsub"))
        .args([
            "simulate",
            "--preset",
            "mequinenza",
            "--quiet",
            "--duration",
            &duration,
            "--out",
        ])
        .arg(&dive)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "simulate: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    run(&["navigate", "--smooth"], &dive);
    run(&["mosaic"], &dive);
    run(&["targets"], &dive);

    let mosaic = json("gdalinfo", &dive.join("mosaic.tif"));
    let epsg_of = |info: &serde_json::Value| {
        let wkt = info["coordinateSystem"]["wkt"].as_str().unwrap().to_string();
        wkt.rsplit("ID[\"EPSG\",")
            .next()
            .unwrap()
            .trim_end_matches([']', '\n', ' '])
            .to_string()
    };
    let epsg = epsg_of(&mosaic);
    assert!(
        epsg.starts_with("326"),
        "mosaic.tif's CRS is not a northern UTM zone: {epsg}"
    );
    let mgt = testkit::gdal::geo_transform(&mosaic);

    // The rasters: the mosaic's CRS and origin, whole multiples of its pixel, Float32 with nodata.
    for name in ["mosaic-dsm.tif", "density.tif"] {
        let info = json("gdalinfo", &dive.join(name));
        assert_eq!(epsg_of(&info), epsg, "{name}");
        assert_eq!(info["bands"][0]["type"], "Float32", "{name}");
        assert!(info["bands"][0]["noDataValue"].is_number(), "{name}");
        let g = testkit::gdal::geo_transform(&info);
        assert!(
            (g[0] - mgt[0]).abs() < 1e-9 && (g[3] - mgt[3]).abs() < 1e-9,
            "{name}: {g:?} vs {mgt:?}"
        );
        let k = g[1] / mgt[1];
        assert!(
            (k - k.round()).abs() < 1e-6 && k >= 1.0,
            "{name}: cell {} vs pixel {}",
            g[1],
            mgt[1]
        );
    }
    // The vector layers: WGS 84.
    for (name, geometry) in [
        ("mosaic-footprints.geojson", "Polygon"),
        ("targets.geojson", "Point"),
    ] {
        let text = testkit::gdal::ogr_summary(&dive.join(name));
        assert!(
            text.contains(&format!("Geometry: {geometry}")) || text.contains("Feature Count: 0"),
            "{name}: {text}"
        );
        assert!(text.contains("\"WGS 84\""), "{name}: {text}");
    }
    let ply = std::fs::read(dive.join("mosaic-ties.ply")).unwrap();
    assert!(ply.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
    assert!(
        String::from_utf8_lossy(&ply[..400.min(ply.len())]).contains(&format!("comment crs EPSG:{epsg}"))
    );

    // The DSM against the true bottom: every cell with data, its centre taken to {W} through the
    // mosaic's grid (mosaic.json), against the simulator's bottom at the same place shifted by the
    // horizontal offset that fits best (the navigation's error, common to the whole mosaic).
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dive.join("mosaic.json")).unwrap()).unwrap();
    let p2w: Vec<Vec<f64>> =
        serde_json::from_value(report["grid"]["grid"]["pixel_to_world"].clone()).unwrap();
    let dsm = json("gdalinfo", &dive.join("mosaic-dsm.tif"));
    let g = testkit::gdal::geo_transform(&dsm);
    let (cols, rows) = (
        dsm["size"][0].as_u64().unwrap() as usize,
        dsm["size"][1].as_u64().unwrap() as usize,
    );
    let nodata = dsm["bands"][0]["noDataValue"].as_f64().unwrap() as f32;
    let values = testkit::gdal::f32_band(&dive.join("mosaic-dsm.tif"), &dive.join("dsm.raw"));
    let k = g[1] / mgt[1];
    let mut cells = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            let v = values[r * cols + c];
            if v != nodata {
                // The cell's centre in mosaic pixels (centres at whole numbers), then {W}.
                let (pc, pr) = ((c as f64 + 0.5) * k - 0.5, (r as f64 + 0.5) * k - 0.5);
                let n = p2w[0][0] * pc + p2w[0][1] * pr + p2w[0][2];
                let e = p2w[1][0] * pc + p2w[1][1] * pr + p2w[1][2];
                cells.push((n, e, f64::from(v)));
            }
        }
    }
    assert!(cells.len() > 1000, "only {} DSM cells with a depth", cells.len());
    let scenario = sim::ScenarioConfig::load(&dive.join("scenario.toml")).unwrap();
    let seabed = sim::build_seabed(&scenario).unwrap();
    // (RMS, mean) of DSM − true depth with the bottom shifted by (dn, de), over every 7th cell.
    let fit = |dn: f64, de: f64| {
        let r: Vec<f64> = cells
            .iter()
            .step_by(7)
            .map(|&(n, e, d)| d - seabed.height_at(n + dn, e + de))
            .collect();
        let mean = r.iter().sum::<f64>() / r.len() as f64;
        let rms = (r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt();
        let sd = (r.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / r.len() as f64).sqrt();
        (rms, mean, sd)
    };
    let raw = fit(0.0, 0.0);
    // The horizontal offset that fits the relief's shape best (the depth's own bias left aside): a
    // coarse search over ±1 m, then a fine one about its best.
    let mut best = (raw.2, 0.0, 0.0);
    for (step, half, c) in [(0.05, 20, (0.0, 0.0)), (0.01, 5, (f64::NAN, f64::NAN))] {
        let centre = if c.0.is_nan() { (best.1, best.2) } else { c };
        for i in -half..=half {
            for j in -half..=half {
                let (dn, de) = (centre.0 + step * i as f64, centre.1 + step * j as f64);
                let sd = fit(dn, de).2;
                if sd < best.0 {
                    best = (sd, dn, de);
                }
            }
        }
    }
    let at = fit(best.1, best.2);
    eprintln!(
        "DSM: {} cells; from the true bottom as georeferenced {:.1} mm RMS (bias {:.1} mm); after the \
         mosaic's horizontal offset ({:.2} m north, {:.2} m east) {:.1} mm RMS, bias {:.1} mm, {:.1} mm RMS \
         about the bias",
        cells.len(),
        raw.0 * 1e3,
        raw.1 * 1e3,
        best.1,
        best.2,
        at.0 * 1e3,
        at.1 * 1e3,
        at.2 * 1e3
    );
    assert!(
        at.2 < 0.02,
        "DSM {:.4} m RMS about its bias from the true bottom's shape",
        at.2
    );
    assert!(
        at.1.abs() < 0.03,
        "DSM depth bias {:.4} m from the true bottom",
        at.1
    );
    let _ = std::fs::remove_dir_all(&dive);
}
