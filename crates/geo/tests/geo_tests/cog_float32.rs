//! The Float32 COG (height maps, densities) read by its real consumer, GDAL: one Float32 band with its
//! nodata value, description and unit, the CRS and geotransform, the COG layout, the pixels exactly as
//! written, and the first overview's mean over the pixels that hold data. Without `gdalinfo` the test is
//! skipped with a notice, except under CI (`CI=true`), where that is a failure.

use inspecsub_geo::geotiff::{Bands, CogWriter, FloatBand, GeoTiffSpec};
use std::process::Command;

const NODATA: f32 = -9999.0;

fn band() -> FloatBand {
    FloatBand {
        nodata: NODATA,
        description: "depth below the surface".into(),
        unit: "m".into(),
    }
}

/// A 530 × 300 depth ramp with a hole and a NaN column (written as nodata).
fn pattern(w: usize, h: usize) -> Vec<f32> {
    let mut v = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as f64 - 300.0, y as f64 - 100.0);
            v[y * w + x] = if dx * dx + dy * dy < 60.0 * 60.0 {
                NODATA
            } else if x == 7 {
                f32::NAN
            } else {
                (12.0 + 0.003 * x as f64 - 0.002 * y as f64 + 0.01 * ((x * 31 + y * 17) % 13) as f64) as f32
            };
        }
    }
    v
}

#[test]
fn gdal_reads_a_float32_cog_with_nodata_description_unit_and_pixels() {
    if !testkit::gdal::available() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("geo-cog-f32-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("dsm.tif");
    let (w, h) = (530usize, 300usize);
    let spec = GeoTiffSpec {
        width: w as u32,
        height: h as u32,
        epsg: 32631,
        origin_easting_m: 274_188.02,
        origin_northing_m: 4_583_355.98,
        pixel_size_m: 0.02,
        tile_px: 256,
        deflate_level: 6,
    };
    let values = pattern(w, h);
    assert!(
        CogWriter::with_bands(&path, spec.clone(), Bands::Float32).is_err(),
        "a Float32 file needs its nodata value"
    );
    let mut wr = CogWriter::float32(&path, spec.clone(), band()).unwrap();
    // 8-bit rows into a Float32 file are refused, and so is a short row.
    assert!(wr.write_rows(&[0; 530], &[0; 530], 1).is_err());
    assert!(wr.write_f32_rows(&values[..w - 1], 1).is_err());
    for (y0, rows) in [(0usize, 1usize), (1, 200), (201, 99)] {
        wr.write_f32_rows(&values[y0 * w..(y0 + rows) * w], rows).unwrap();
    }
    assert!(!path.exists(), "the file appears only when finished");
    wr.finish().unwrap();
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(leftovers, ["dsm.tif"], "no scratch or partial file is left");

    let out = Command::new("gdalinfo").arg("-json").arg(&path).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("ERROR") && !stderr.contains("Warning"),
        "gdalinfo complained: {stderr}"
    );
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["size"], serde_json::json!([530, 300]));
    assert_eq!(info["metadata"]["IMAGE_STRUCTURE"]["LAYOUT"], "COG");
    assert_eq!(info["metadata"]["IMAGE_STRUCTURE"]["COMPRESSION"], "DEFLATE");
    assert_eq!(info["metadata"]["IMAGE_STRUCTURE"]["PREDICTOR"], "3");
    let wkt = info["coordinateSystem"]["wkt"].as_str().unwrap();
    assert!(wkt.contains("ID[\"EPSG\",32631]"), "{wkt}");
    let gt = testkit::gdal::geo_transform(&info);
    let want = [274_188.02, 0.02, 0.0, 4_583_355.98, 0.0, -0.02];
    for (g, w) in gt.iter().zip(want) {
        assert!((g - w).abs() < 1e-9, "geotransform {gt:?} vs {want:?}");
    }
    let bands = info["bands"].as_array().unwrap();
    assert_eq!(bands.len(), 1);
    let b = &bands[0];
    assert_eq!(b["type"], "Float32");
    assert_eq!(b["noDataValue"].as_f64(), Some(f64::from(NODATA)));
    assert_eq!(b["description"], "depth below the surface");
    assert_eq!(b["unit"], "m");
    assert_eq!(b["block"], serde_json::json!([256, 256]));
    let ovr: Vec<_> = b["overviews"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["size"].clone())
        .collect();
    // 530×300 → 265×150 → 133×75 (fits one tile).
    assert_eq!(
        ovr,
        vec![serde_json::json!([265, 150]), serde_json::json!([133, 75])]
    );

    // The pixels as GDAL decodes them: exactly what was written, NaN as nodata.
    let raw = dir.join("readback.raw");
    let st = Command::new("gdal_translate")
        .args(["-q", "-of", "ENVI"])
        .arg(&path)
        .arg(&raw)
        .status()
        .unwrap();
    assert!(st.success());
    let floats = |bytes: &[u8]| -> Vec<f32> {
        bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    };
    let back = floats(&std::fs::read(&raw).unwrap());
    assert_eq!(back.len(), w * h);
    for (k, (&b, &v)) in back.iter().zip(&values).enumerate() {
        let want = if v.is_finite() { v } else { NODATA };
        assert!(b == want, "pixel {k}: {b} read, {want} written");
    }

    // The overview: the mean of the children with data, nodata where none has.
    let raw1 = dir.join("ovr.raw");
    let st = Command::new("gdal_translate")
        .args(["-q", "-of", "ENVI", "-ovr", "0"])
        .arg(&path)
        .arg(&raw1)
        .status()
        .unwrap();
    assert!(st.success());
    let o = floats(&std::fs::read(&raw1).unwrap());
    assert_eq!(o.len(), 265 * 150);
    // Inside the hole; on the NaN column (3 = 7 / 2: one child of each pair has data); in the open.
    assert_eq!(o[50 * 265 + 150], NODATA);
    for (ox, oy) in [(3usize, 40usize), (200, 120)] {
        let (mut sum, mut n) = (0.0f64, 0);
        for (x, y) in [(0, 0), (1, 0), (0, 1), (1, 1)].map(|(dx, dy)| (2 * ox + dx, 2 * oy + dy)) {
            let v = values[y * w + x];
            if v.is_finite() && v != NODATA {
                sum += f64::from(v);
                n += 1;
            }
        }
        assert!(n > 0);
        let got = o[oy * 265 + ox];
        assert!(
            (f64::from(got) - sum / n as f64).abs() < 1e-5,
            "overview ({ox}, {oy}): {got} vs {}",
            sum / n as f64
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
